//! `starplate._starplate`: the Rust half of the Python module (PyO3 + the `numpy` crate).
//!
//! Everything here is a thin layer over the library: a configuration is parsed and validated
//! by `starplate::config` (so Python sees the CLI's messages), frames are drawn by
//! `starplate::views::render_views` (so they equal the CLI's byte for byte), stars are measured
//! by `starplate::centroid`. The package's Python half (`python/starplate/`) turns what this
//! returns into numpy columns, structured arrays and pandas frames. The GIL is released while a
//! frame renders, a frame is centroided, or a campaign or batch runs.

use std::path::{Path, PathBuf};

use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::create_exception;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use starplate::batch::{self, BatchEvent, Shard};
use starplate::centroid::detect::DetectionFilter;
use starplate::centroid::image::{Image, Pixel};
use starplate::centroid::matching::{match_stars, stats, visible_truth, TruthPoint};
use starplate::centroid::{centroid_frame, CentroidParams, CentroidReport, Method};
use starplate::config::{Config as Cfg, DEFAULT_SCENE_TOML};
use starplate::frame::{RenderOptions, RenderedFrame};
use starplate::io::atlas_cache::AtlasCache;
use starplate::io::fits::{header_cards, CardValue, FitsMeta};
use starplate::io::Format;
use starplate::optics::atlas::Atlas;
use starplate::render::{build_atlas_cached, BackendChoice, Renderer};
use starplate::rig::Rig;
use starplate::truth::TruthStar;
use starplate::views::{fits_meta, render_views, View};

create_exception!(
    _starplate,
    GpuError,
    PyRuntimeError,
    "A GPU fault: no adapter for the backend asked for, a shader that does not compile, or a \
     device error or loss while rendering."
);

/// The library's error as the Python exception a user expects: a bad value or configuration is
/// a `ValueError` (the message names the key, its value and its valid range, or the file, line
/// and column), a missing file a `FileNotFoundError`, other I/O an `OSError`, a device fault a
/// `GpuError`.
fn py_err(e: starplate::Error) -> PyErr {
    use starplate::Error as E;
    let message = e.to_string();
    match &e {
        E::OutOfRange { .. } | E::Invalid { .. } | E::Config { .. } | E::Format { .. } => {
            PyValueError::new_err(message)
        }
        E::NoAdapter { .. } | E::Shader { .. } | E::Gpu { .. } => GpuError::new_err(message),
        E::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(message)
        }
        E::Io { .. } => PyOSError::new_err(message),
        _ => PyRuntimeError::new_err(message),
    }
}

fn value_err(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// A JSON value as Python objects (dict, list, str, int, float, bool, None).
fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value as J;
    Ok(match v {
        J::Null => py.None().into_bound(py),
        J::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        J::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(u)) => u.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        J::String(s) => PyString::new(py, s).into_any(),
        J::Array(a) => {
            let items = a
                .iter()
                .map(|x| json_to_py(py, x))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any()
        }
        J::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

fn to_json<T: serde::Serialize>(v: &T) -> PyResult<serde_json::Value> {
    serde_json::to_value(v).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// A Python value as a TOML value, for `Config.replace`; `key` names it in errors.
fn py_to_toml(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml_edit::Value> {
    use toml_edit::Value as T;
    if v.is_instance_of::<PyBool>() {
        return Ok(T::from(v.extract::<bool>()?));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v
            .extract()
            .map_err(|_| value_err(format!("`{key}`: the integer {v} does not fit 64 bits")))?;
        return Ok(T::from(i));
    }
    if v.is_instance_of::<PyFloat>() {
        let f: f64 = v.extract()?;
        if !f.is_finite() {
            return Err(value_err(format!("`{key}` = {f}: a value must be finite")));
        }
        return Ok(T::from(f));
    }
    if let Ok(s) = v.cast::<PyString>() {
        return Ok(T::from(s.to_str()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml_edit::InlineTable::new();
        for (k, x) in d.iter() {
            let k: String = k
                .extract()
                .map_err(|_| value_err(format!("`{key}`: table keys must be strings")))?;
            let sub = py_to_toml(&format!("{key}.{k}"), &x)?;
            t.insert(&k, sub);
        }
        return Ok(T::InlineTable(t));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut a = toml_edit::Array::new();
        for (i, x) in v.try_iter()?.enumerate() {
            a.push(py_to_toml(&format!("{key}[{i}]"), &x?)?);
        }
        return Ok(T::Array(a));
    }
    // numpy scalars and anything else that is a number.
    if let Ok(f) = v.extract::<f64>() {
        if v.hasattr("dtype")? && v.getattr("dtype")?.getattr("kind")?.extract::<String>()? != "f" {
            if let Ok(i) = v.extract::<i64>() {
                return Ok(T::from(i));
            }
        }
        return py_to_toml(key, &PyFloat::new(v.py(), f).into_any());
    }
    Err(value_err(format!(
        "`{key}`: {} is not a TOML value (bool, int, float, str, list or dict)",
        v.get_type().name()?
    )))
}

/// Sets dotted `key` of `doc` to `value`, making the tables on the way.
fn set_dotted(
    doc: &mut toml_edit::DocumentMut,
    key: &str,
    value: toml_edit::Value,
) -> PyResult<()> {
    let parts: Vec<&str> = key.split('.').collect();
    if key.is_empty() || parts.iter().any(|p| p.is_empty()) {
        return Err(value_err(format!(
            "`{key}`: expected a dotted key such as \"pointing.ra_deg\""
        )));
    }
    let (last, tables) = parts.split_last().expect("a key has one part at least");
    let mut t: &mut dyn toml_edit::TableLike = doc.as_table_mut();
    for (i, p) in tables.iter().enumerate() {
        if t.get(p).is_none() {
            let mut new = toml_edit::Table::new();
            new.set_implicit(true);
            t.insert(p, toml_edit::Item::Table(new));
        }
        let item = t.get_mut(p).expect("just inserted");
        t = item.as_table_like_mut().ok_or_else(|| {
            value_err(format!(
                "`{key}`: `{}` is a value, not a table",
                parts[..=i].join(".")
            ))
        })?;
    }
    t.insert(last, toml_edit::Item::Value(value));
    Ok(())
}

/// A starplate configuration: the TOML text it came from (comments kept) and the validated
/// values. Immutable: `replace` returns a new one.
#[pyclass(name = "Config", module = "starplate._starplate", frozen)]
#[derive(Clone)]
struct PyConfig {
    text: String,
    source: String,
    cfg: Cfg,
}

impl PyConfig {
    fn parse(text: String, source: String) -> PyResult<Self> {
        let cfg = Cfg::from_toml(&text, Path::new(&source)).map_err(py_err)?;
        Ok(Self { text, source, cfg })
    }
}

/// Whether a `str` argument names a file rather than holding TOML: one non-empty line, no `=`
/// and no `[` (an empty text is the all-defaults configuration).
fn looks_like_path(s: &str) -> bool {
    !s.trim().is_empty()
        && !s.contains('\n')
        && !s.contains('=')
        && !s.trim_start().starts_with('[')
}

#[pymethods]
impl PyConfig {
    /// The default scene (`assets/default_scene.toml`, embedded): Orion's belt from the
    /// Hipparcos catalogue through the rig, on a 2048×2048 star tracker.
    #[staticmethod]
    fn default() -> PyResult<Self> {
        Self::parse(
            DEFAULT_SCENE_TOML.to_owned(),
            "assets/default_scene.toml".into(),
        )
    }

    /// A configuration from TOML text, or from a file (a `pathlib.Path`, or a `str` of one
    /// line without `=`). Every key is optional. Raises `ValueError` naming the file, line,
    /// column and key, or the key and its valid range; `FileNotFoundError` for a missing file.
    #[staticmethod]
    fn from_toml(text_or_path: &Bound<'_, PyAny>) -> PyResult<Self> {
        let path: Option<PathBuf> = if text_or_path.hasattr("__fspath__")? {
            Some(text_or_path.call_method0("__fspath__")?.extract()?)
        } else {
            let s: String = text_or_path.extract().map_err(|_| {
                value_err("Config.from_toml takes TOML text (str) or a path (str or os.PathLike)")
            })?;
            if looks_like_path(&s) {
                Some(PathBuf::from(s))
            } else {
                return Self::parse(s, "<string>".into());
            }
        };
        let path = path.expect("a path when not text");
        let text = std::fs::read_to_string(&path).map_err(|source| {
            py_err(starplate::Error::Io {
                path: path.clone(),
                source,
            })
        })?;
        Self::parse(text, path.display().to_string())
    }

    /// A copy with dotted keys set, e.g. `{"pointing.ra_deg": 10.0, "frame.width_px": 512}`,
    /// validated as a whole (the CLI's messages: `ValueError` names the key).
    fn replace(&self, changes: &Bound<'_, PyDict>) -> PyResult<Self> {
        let mut doc: toml_edit::DocumentMut = self
            .text
            .parse()
            .map_err(|e: toml_edit::TomlError| value_err(format!("{}: {e}", self.source)))?;
        for (k, v) in changes.iter() {
            let key: String = k
                .extract()
                .map_err(|_| value_err("Config.replace: keys must be dotted strings"))?;
            let value = py_to_toml(&key, &v)?;
            set_dotted(&mut doc, &key, value)?;
        }
        Self::parse(doc.to_string(), format!("{} (replaced)", self.source))
    }

    /// The configuration's TOML text, its comments kept; `Config.from_toml` reads it back.
    fn to_toml(&self) -> String {
        self.text.clone()
    }

    /// Every value with its defaults filled in, as nested dicts.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &to_json(&self.cfg)?)
    }

    /// Checks every value again (a `Config` is validated when it is made); returns the
    /// warnings, such as tables the scene's kind ignores. Raises `ValueError` on an error.
    fn validate(&self) -> PyResult<Vec<String>> {
        self.cfg.validate().map_err(py_err)?;
        Ok(self.cfg.warnings())
    }

    /// The value at a dotted key, e.g. `cfg["detector.gain_e_per_adu"]`.
    fn __getitem__<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        let all = to_json(&self.cfg)?;
        let mut v = &all;
        for p in key.split('.') {
            v = v.get(p).ok_or_else(|| {
                pyo3::exceptions::PyKeyError::new_err(format!("`{key}`: no such key"))
            })?;
        }
        json_to_py(py, v)
    }

    fn __repr__(&self) -> String {
        format!(
            "starplate.Config(source={:?}, scene={:?}, {}x{} px)",
            self.source,
            self.cfg.scene.kind.name(),
            self.cfg.frame.width_px,
            self.cfg.frame.height_px
        )
    }
}

fn parse_backend(s: &str) -> PyResult<BackendChoice> {
    match s {
        "auto" => Ok(BackendChoice::Auto),
        "vulkan" => Ok(BackendChoice::Vulkan),
        "gl" => Ok(BackendChoice::Gl),
        "cpu" => Ok(BackendChoice::Cpu),
        _ => Err(value_err(format!(
            "`backend` = {s:?}: expected auto, vulkan, gl or cpu"
        ))),
    }
}

fn parse_cache(arg: Option<&Bound<'_, PyAny>>) -> PyResult<AtlasCache> {
    Ok(match arg {
        None => AtlasCache::user(),
        Some(a) if a.is_instance_of::<PyBool>() && !a.extract::<bool>()? => AtlasCache::Off,
        Some(a) => {
            let p: PathBuf = if a.hasattr("__fspath__")? {
                a.call_method0("__fspath__")?.extract()?
            } else {
                let s: String = a.extract().map_err(|_| {
                    value_err("`atlas_cache`: a folder (str or os.PathLike), \"off\" or False")
                })?;
                if s == "off" {
                    return Ok(AtlasCache::Off);
                }
                PathBuf::from(s)
            };
            AtlasCache::Dir(p)
        }
    })
}

/// What a configuration's frames share: its rig, its scene's stars and its PSF atlas.
struct Prepared {
    text: String,
    rig: Rig,
    stars: Vec<TruthStar>,
    atlas: Option<Atlas>,
}

/// A renderer: one backend, opened once and reused, with the last configuration's rig, stars
/// and atlas kept so that frames of one configuration share them.
#[pyclass(name = "Renderer", module = "starplate._starplate")]
struct PyRenderer {
    inner: Renderer,
    cache: AtlasCache,
    prepared: Option<Prepared>,
}

impl PyRenderer {
    fn prepare(&mut self, cfg: &PyConfig) -> starplate::Result<()> {
        if self.prepared.as_ref().is_some_and(|p| p.text == cfg.text) {
            return Ok(());
        }
        let rig = cfg.cfg.rig()?;
        let stars = starplate::scene::build(&rig.scene)?;
        let (atlas, _) = build_atlas_cached(&rig, &self.inner, &self.cache)?;
        self.prepared = Some(Prepared {
            text: cfg.text.clone(),
            rig,
            stars,
            atlas,
        });
        Ok(())
    }

    fn draw(
        &mut self,
        cfg: &PyConfig,
        views: &[View],
        frame: u32,
        want_expected: bool,
    ) -> starplate::Result<Drawn> {
        self.prepare(cfg)?;
        let p = self.prepared.as_ref().expect("prepared");
        let opts = RenderOptions {
            want_expected,
            poison: false,
        };
        let frames = render_views(
            &mut self.inner,
            &p.rig,
            &p.stars,
            views,
            frame,
            &opts,
            p.atlas.as_ref(),
        )?;
        let (backend, adapter) = (self.inner.backend_name(), self.inner.adapter());
        Ok(frames
            .into_iter()
            .map(|vf| {
                let meta = fits_meta(&p.rig, vf.view, frame, backend.clone(), adapter.clone());
                (vf.view, vf.frame, vf.truth_stars, vf.truth.to_json(), meta)
            })
            .collect())
    }
}

type Drawn = Vec<(
    View,
    RenderedFrame,
    Vec<TruthStar>,
    serde_json::Value,
    FitsMeta,
)>;

fn view_of(name: &str) -> PyResult<View> {
    View::ALL
        .into_iter()
        .find(|v| v.name() == name)
        .ok_or_else(|| {
            value_err(format!(
                "`view` = {name:?}: expected star-sensor, autocollimator or x-ccd"
            ))
        })
}

fn make_frame(
    py: Python<'_>,
    d: (
        View,
        RenderedFrame,
        Vec<TruthStar>,
        serde_json::Value,
        FitsMeta,
    ),
) -> PyResult<PyFrame> {
    let (view, f, truth_stars, view_truth, meta) = d;
    let (w, h) = (f.width_px as usize, f.height_px as usize);
    // The frame's vectors become the arrays' memory: no copy.
    let image = PyArray1::from_vec(py, f.adu).reshape([h, w])?.unbind();
    let expected = match f.expected_e {
        Some(e) => Some(PyArray1::from_vec(py, e).reshape([h, w])?.unbind()),
        None => None,
    };
    Ok(PyFrame {
        image,
        expected,
        truth_stars,
        view_truth,
        meta,
        view,
        width: f.width_px,
        height: f.height_px,
    })
}

#[pymethods]
impl PyRenderer {
    /// Opens a backend: "auto" (the first GPU adapter, Vulkan then GL, else the CPU reference
    /// with a `RuntimeWarning`), "vulkan", "gl" or "cpu" (the f64 reference). `atlas_cache`:
    /// where PSF atlases are kept (a folder; "off" or False for none; default the user's cache,
    /// as the CLI's). Raises `GpuError` when an explicit GPU backend has no adapter.
    #[new]
    #[pyo3(signature = (backend = "auto", atlas_cache = None))]
    fn new(
        py: Python<'_>,
        backend: &str,
        atlas_cache: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let choice = parse_backend(backend)?;
        let cache = parse_cache(atlas_cache)?;
        let (inner, warning) = py.detach(|| Renderer::open(choice)).map_err(py_err)?;
        if let Some(w) = warning {
            PyErr::warn(
                py,
                &py.get_type::<pyo3::exceptions::PyRuntimeWarning>(),
                &std::ffi::CString::new(w).unwrap_or_default(),
                1,
            )?;
        }
        Ok(Self {
            inner,
            cache,
            prepared: None,
        })
    }

    /// The adapter, as "name (driver, backend)", or the CPU reference's description.
    #[getter]
    fn adapter(&self) -> String {
        self.inner.adapter()
    }

    /// "cpu", "vulkan" or "gl".
    #[getter]
    fn backend(&self) -> String {
        self.inner.backend_name()
    }

    /// Renders view `view` of frame `frame` of `cfg` (frame i draws its noise from counter
    /// word i: frames are independent); `expected` false skips reading back the noiseless
    /// image (`Frame.expected` is then None). The GIL is released while it renders.
    #[pyo3(signature = (cfg, frame = 0, view = "star-sensor", expected = true))]
    fn render(
        &mut self,
        py: Python<'_>,
        cfg: &PyConfig,
        frame: u32,
        view: &str,
        expected: bool,
    ) -> PyResult<PyFrame> {
        let v = view_of(view)?;
        let mut drawn = py
            .detach(|| self.draw(cfg, &[v], frame, expected))
            .map_err(py_err)?;
        make_frame(py, drawn.remove(0))
    }

    /// Renders the rig's three views of frame `frame` from one truth: a dict from view name
    /// ("star-sensor", "autocollimator", "x-ccd") to its `Frame`.
    #[pyo3(signature = (cfg, frame = 0, expected = true))]
    fn render_views<'py>(
        &mut self,
        py: Python<'py>,
        cfg: &PyConfig,
        frame: u32,
        expected: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let drawn = py
            .detach(|| self.draw(cfg, &View::ALL, frame, expected))
            .map_err(py_err)?;
        let d = PyDict::new(py);
        for x in drawn {
            let name = x.0.name();
            d.set_item(name, make_frame(py, x)?)?;
        }
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "starplate.Renderer(backend={:?}, adapter={:?})",
            self.inner.backend_name(),
            self.inner.adapter()
        )
    }
}

/// One rendered view of a frame: the image, the noiseless expected electrons, the truth and the
/// FITS header. The package's `starplate.Frame` wraps it.
#[pyclass(name = "Frame", module = "starplate._starplate")]
struct PyFrame {
    image: Py<PyArray2<u16>>,
    expected: Option<Py<PyArray2<f32>>>,
    truth_stars: Vec<TruthStar>,
    view_truth: serde_json::Value,
    meta: FitsMeta,
    view: View,
    width: u32,
    height: u32,
}

fn card_to_py<'py>(py: Python<'py>, v: &CardValue) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        CardValue::Float(f) => f.into_pyobject(py)?.into_any(),
        CardValue::Int(i) => i.into_pyobject(py)?.into_any(),
        CardValue::Str(s) => PyString::new(py, s).into_any(),
    })
}

#[pymethods]
impl PyFrame {
    /// The frame's ADU, numpy uint16 of shape (height, width), row 0 first.
    #[getter]
    fn image(&self, py: Python<'_>) -> Py<PyArray2<u16>> {
        self.image.clone_ref(py)
    }

    /// The noiseless expected image, electrons, float32 of shape (height, width).
    #[getter]
    fn expected(&self, py: Python<'_>) -> Option<Py<PyArray2<f32>>> {
        self.expected.as_ref().map(|e| e.clone_ref(py))
    }

    /// "star-sensor", "autocollimator" or "x-ccd".
    #[getter]
    fn view(&self) -> &'static str {
        self.view.name()
    }

    /// The frame index.
    #[getter]
    fn frame(&self) -> u32 {
        self.meta.frame
    }

    /// The truth table: (the truth CSV's columns in its order, its rows as dicts; None where a
    /// row leaves a column empty).
    fn truth_rows<'py>(&self, py: Python<'py>) -> PyResult<(Vec<String>, Bound<'py, PyAny>)> {
        let rows = starplate::io::truth::truth_rows(&self.truth_stars, self.width, self.height);
        let columns = rows
            .first()
            .map(starplate::io::truth::truth_columns)
            .unwrap_or_default();
        Ok((columns, json_to_py(py, &to_json(&rows)?)?))
    }

    /// The view's own truth (the truth JSON's `view`: rotations, returns, the PSF model).
    fn view_truth<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &self.view_truth)
    }

    /// The FITS header cards, in the file's order: a list of (key, value, comment).
    fn header_cards<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let mut items = Vec::new();
        for (key, value, comment) in [
            ("SIMPLE", CardValue::Str("T".into()), "conforms to FITS"),
            (
                "BITPIX",
                CardValue::Int(16),
                "unsigned 16-bit (BZERO 32768)",
            ),
            ("NAXIS", CardValue::Int(2), ""),
            ("NAXIS1", CardValue::Int(i64::from(self.width)), "columns"),
            ("NAXIS2", CardValue::Int(i64::from(self.height)), "rows"),
            // Unsigned 16-bit data as FITS stores it: signed, offset by 32768.
            (
                "BZERO",
                CardValue::Float(32768.0),
                "offset data range to unsigned",
            ),
            ("BSCALE", CardValue::Float(1.0), "default scaling factor"),
        ] {
            if key == "SIMPLE" {
                // SIMPLE is a logical card: True in Python.
                items.push(PyTuple::new(
                    py,
                    [
                        PyString::new(py, key).into_any(),
                        PyBool::new(py, true).to_owned().into_any(),
                        PyString::new(py, comment).into_any(),
                    ],
                )?);
                continue;
            }
            items.push(PyTuple::new(
                py,
                [
                    PyString::new(py, key).into_any(),
                    card_to_py(py, &value)?,
                    PyString::new(py, comment).into_any(),
                ],
            )?);
        }
        for c in header_cards(&self.meta) {
            items.push(PyTuple::new(
                py,
                [
                    PyString::new(py, &c.key).into_any(),
                    card_to_py(py, &c.value)?,
                    PyString::new(py, &c.comment).into_any(),
                ],
            )?);
        }
        PyList::new(py, items)
    }

    /// Writes the frame's files into `dir` (made if missing), each atomically: `formats` of
    /// "fits", "png16", "exr", "npy", "preview" (default fits, png16, exr, as `starplate
    /// render`), and always the truth CSV and JSON. Writes the arrays as they are now.
    /// Returns the paths written.
    #[pyo3(signature = (dir, formats = None))]
    fn write(
        &self,
        py: Python<'_>,
        dir: PathBuf,
        formats: Option<Vec<String>>,
    ) -> PyResult<Vec<PathBuf>> {
        let formats: Vec<Format> = match formats {
            None => vec![Format::Fits, Format::Png16, Format::Exr],
            Some(f) => f
                .iter()
                .map(|s| {
                    serde_json::from_value(serde_json::Value::String(s.clone())).map_err(|_| {
                        value_err(format!(
                            "`formats`: {s:?} is not one of fits, png16, exr, npy, preview"
                        ))
                    })
                })
                .collect::<PyResult<_>>()?,
        };
        let image = self.image.bind(py).readonly();
        let adu = image
            .as_slice()
            .map_err(|e| value_err(format!("`image`: {e}")))?
            .to_vec();
        let expected = match &self.expected {
            Some(e) => Some(
                e.bind(py)
                    .readonly()
                    .as_slice()
                    .map_err(|e| value_err(format!("`expected`: {e}")))?
                    .to_vec(),
            ),
            None => None,
        };
        let frame = RenderedFrame {
            width_px: self.width,
            height_px: self.height,
            adu,
            expected_e: expected,
            cosmic_rays: Vec::new(),
            timings: Default::default(),
        };
        py.detach(|| {
            std::fs::create_dir_all(&dir).map_err(|source| starplate::Error::Io {
                path: dir.clone(),
                source,
            })?;
            starplate::io::write_frame_formats(
                &dir,
                &frame,
                &self.truth_stars,
                &self.meta,
                Some(&self.view_truth),
                &formats,
            )
        })
        .map_err(py_err)
    }
}

fn parse_method(s: &str) -> PyResult<Method> {
    s.parse::<Method>()
        .map_err(|e| value_err(format!("`method`: {e}")))
}

/// Truth for `centroid`: ids, x [px], y [px] and whether the truth places the star outside
/// the frame.
type TruthColumns<'py> = (
    PyReadonlyArray1<'py, u32>,
    PyReadonlyArray1<'py, f64>,
    PyReadonlyArray1<'py, f64>,
    PyReadonlyArray1<'py, bool>,
);

fn run_centroid<T: Pixel + numpy::Element>(
    py: Python<'_>,
    a: &PyReadonlyArray2<'_, T>,
    p: &CentroidParams,
) -> PyResult<(usize, usize, CentroidReport)> {
    let shape = a.shape();
    let (h, w) = (shape[0], shape[1]);
    let data = a
        .as_slice()
        .map_err(|e| value_err(format!("`image`: {e} (pass a C-contiguous array)")))?;
    let report = py
        .detach(|| centroid_frame(&Image::new(w, h, data)?, p, None))
        .map_err(py_err)?;
    Ok((w, h, report))
}

/// Detects and measures the stars of a 2-D image (uint16 or float32; the package converts other
/// dtypes). Returns a dict: "stars" (a list of dicts: x, y, flux, background, snr, fwhm_px,
/// sigma_x_px, sigma_y_px, area_px, peak, flags), "background_adu", "noise_adu",
/// "rejected_point_like", "timings", and with truth (ids, x, y, outside flags) "match".
#[pyfunction]
#[pyo3(signature = (image, method = "gauss", gain = None, saturation = None, psf_sigma = None,
    detect = "matched", threshold_sigma = 5.0, min_area = 2, min_star_sigma = 0.5, tile = 64,
    truth = None, gate = 2.0))]
#[expect(
    clippy::too_many_arguments,
    reason = "a Python function's keyword arguments, one Rust parameter each"
)]
fn centroid<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    method: &str,
    gain: Option<f64>,
    saturation: Option<f64>,
    psf_sigma: Option<f64>,
    detect: &str,
    threshold_sigma: f64,
    min_area: usize,
    min_star_sigma: f64,
    tile: usize,
    truth: Option<TruthColumns<'py>>,
    gate: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let mut p = CentroidParams {
        method: parse_method(method)?,
        psf_sigma_px: psf_sigma,
        ..Default::default()
    };
    p.detect.filter = match detect {
        "matched" => DetectionFilter::Matched,
        "raw" => DetectionFilter::Raw,
        _ => {
            return Err(value_err(format!(
                "`detect` = {detect:?}: expected matched or raw"
            )))
        }
    };
    for (key, v) in [("threshold_sigma", threshold_sigma), ("gate", gate)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(value_err(format!("`{key}` = {v} must be positive")));
        }
    }
    if !(min_star_sigma.is_finite() && (0.1..=64.0).contains(&min_star_sigma)) {
        return Err(value_err(format!(
            "`min_star_sigma` = {min_star_sigma} must be within 0.1–64 px"
        )));
    }
    if let Some(g) = gain {
        if !(g.is_finite() && g > 0.0) {
            return Err(value_err(format!("`gain` = {g} must be positive")));
        }
    }
    if let Some(s) = psf_sigma {
        if !(s.is_finite() && (0.1..=64.0).contains(&s)) {
            return Err(value_err(format!(
                "`psf_sigma` = {s} must be within 0.1–64 px"
            )));
        }
    }
    p.background.tile_px = tile;
    p.detect.threshold_sigma = threshold_sigma;
    p.detect.min_area_px = min_area.max(1);
    p.detect.min_star_sigma_px = min_star_sigma;
    p.detect.gain_e_per_adu = gain;
    p.detect.saturation_adu = saturation;
    let (w, h, report) = if let Ok(a) = image.extract::<PyReadonlyArray2<'py, u16>>() {
        run_centroid(py, &a, &p)?
    } else if let Ok(a) = image.extract::<PyReadonlyArray2<'py, f32>>() {
        run_centroid(py, &a, &p)?
    } else {
        return Err(value_err(
            "`image`: expected a 2-D uint16 or float32 numpy array",
        ));
    };
    let mut out = serde_json::json!({
        "width": w,
        "height": h,
        "method": p.method.name(),
        "background_adu": report.background_adu,
        "noise_adu": report.noise_adu,
        "rejected_point_like": report.rejected_point_like,
        "timings": to_json(&report.timings)?,
        "stars": to_json(&report.stars)?,
    });
    if let Some((ids, xs, ys, outside)) = truth {
        let (ids, xs, ys, outside) = (
            ids.as_array(),
            xs.as_array(),
            ys.as_array(),
            outside.as_array(),
        );
        let n = ids.len();
        if xs.len() != n || ys.len() != n || outside.len() != n {
            return Err(value_err("`truth`: its columns differ in length"));
        }
        let points = (0..n).map(|i| {
            (
                TruthPoint {
                    id: ids[i],
                    x_px: xs[i],
                    y_px: ys[i],
                },
                outside[i],
            )
        });
        let visible = visible_truth(points, w, h);
        let pairs = match_stars(&visible, &report.stars, gate);
        out["match"] = to_json(&stats(&pairs, visible.len(), report.stars.len()))?;
    }
    json_to_py(py, &out)
}

/// The star plate for an attitude: the Hipparcos stars of V ≤ `mag_limit` in a square field
/// of `field_deg`, drilled at f·tan θ. Returns the CLI's `plate` output as a dict: the
/// attitude, "pinholes" (the plate CSV's rows), "merged" and "dropped" pairs. `out`, if given,
/// also writes the plate CSV.
#[pyfunction]
#[pyo3(signature = (ra_deg = 0.0, dec_deg = 0.0, roll_deg = 0.0, mag_limit = 6.5, field_deg = 12.0,
    epoch_jyear = 1991.25, focal_length_mm = 1122.5, pinhole_um = 25.0, min_separation_mm = 0.25,
    merge = true, quaternion = None, out = None))]
#[expect(
    clippy::too_many_arguments,
    reason = "a Python function's keyword arguments, one Rust parameter each"
)]
fn plate<'py>(
    py: Python<'py>,
    ra_deg: f64,
    dec_deg: f64,
    roll_deg: f64,
    mag_limit: f64,
    field_deg: f64,
    epoch_jyear: f64,
    focal_length_mm: f64,
    pinhole_um: f64,
    min_separation_mm: f64,
    merge: bool,
    quaternion: Option<[f64; 4]>,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let req = starplate::sky::plate::PlateRequest {
        ra_deg,
        dec_deg,
        roll_deg,
        mag_limit,
        field_deg,
        epoch_jyear,
        focal_length_mm,
        pinhole_um,
        min_separation_mm,
        merge,
        quaternion,
    };
    let made = py
        .detach(|| -> starplate::Result<_> {
            let made = req.make(&starplate::sky::catalog::Catalog::embedded())?;
            if let Some(o) = &out {
                starplate::sky::plate::write_plate_csv(o, &made.plate)?;
            }
            Ok(made)
        })
        .map_err(py_err)?;
    json_to_py(py, &made.to_json())
}

/// The optics report of `cfg`'s collimator (the CLI's `optics report --json`): per field the
/// wavefront, Strehl, MTF at 38 lp/mm, encircled energy and distortion. `out`, if given, also
/// writes its files there.
#[pyfunction]
#[pyo3(signature = (cfg, out = None))]
fn optics_report<'py>(
    py: Python<'py>,
    cfg: &PyConfig,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let r = py
        .detach(|| -> starplate::Result<_> {
            let optics = cfg.cfg.collimator_optics()?;
            match &out {
                Some(dir) => starplate::optics::report::write(&optics, dir),
                None => Ok(starplate::optics::report::compute(&optics)?.0),
            }
        })
        .map_err(py_err)?;
    json_to_py(py, &to_json(&r)?)
}

/// The thermal campaign (the CLI's `campaign --json`): `temps` in °C (a list, or the CLI's
/// "-25:60:5"), `frames_per_temp` star frames at each, on `renderer`'s backend. Returns the
/// report: "rates" (s, s⊗b, b against their truths, ″/°C), "temperatures", "adapter",
/// "elapsed_s".
#[pyfunction]
#[pyo3(signature = (cfg, temps, frames_per_temp = 16, renderer = None))]
fn campaign<'py>(
    py: Python<'py>,
    cfg: &PyConfig,
    temps: &Bound<'py, PyAny>,
    frames_per_temp: u32,
    renderer: Option<&Bound<'py, PyRenderer>>,
) -> PyResult<Bound<'py, PyAny>> {
    let temps_c: Vec<f64> = if let Ok(s) = temps.extract::<String>() {
        starplate::campaign::parse_temps(&s).map_err(py_err)?
    } else {
        temps
            .extract()
            .map_err(|_| value_err("`temps`: a list of °C or a range \"-25:60:5\""))?
    };
    if temps_c.len() < 2 || temps_c.iter().any(|t| !t.is_finite()) {
        return Err(value_err("`temps`: at least two finite temperatures, °C"));
    }
    if !(1..=1000).contains(&frames_per_temp) {
        return Err(value_err(format!(
            "`frames_per_temp` = {frames_per_temp}: expected 1…1000 star frames a temperature"
        )));
    }
    let params = starplate::campaign::CampaignParams {
        temps_c,
        thermal: cfg.cfg.thermal.model(),
        measurement_matrix: cfg.cfg.thermal.measurement_matrix,
        star_frames_per_temperature: frames_per_temp,
        atlas_cache: AtlasCache::user(),
        errors: Default::default(),
    };
    let rep = match renderer {
        Some(r) => {
            let mut r = r.borrow_mut();
            let inner = &mut r.inner;
            py.detach(|| starplate::campaign::run(inner, &cfg.cfg, &params, |_, _| {}))
        }
        None => py.detach(|| {
            let (mut inner, _) = Renderer::open(BackendChoice::Auto)?;
            starplate::campaign::run(&mut inner, &cfg.cfg, &params, |_, _| {})
        }),
    }
    .map_err(py_err)?;
    json_to_py(
        py,
        &serde_json::json!({
            "rates": to_json(&rep.rates)?,
            "elapsed_s": rep.elapsed_s,
            "adapter": rep.adapter,
            "temperatures": to_json(&rep.temperatures)?,
        }),
    )
}

/// The Monte Carlo error budget of `cfg`'s calibration (the CLI's `budget --json`): `trials`
/// campaigns with the `[budget]` effects drawn per trial, the first `sensitivity_trials` also
/// each effect alone and all but it; one file per trial under `out/trials/` (a rerun keeps
/// them). `shard` (i, n) runs trials i, i + n, … and the report then covers this shard's
/// trials only (`budget_merge` summarises every shard's). Returns "trials", "rates" (mean,
/// sigma, p95 |error| per range, axis and quantity, ″/°C), "sensitivity", "meets_0_02",
/// "dominant_effect", "noise_only_sigma_arcsec_per_c", "elapsed_s".
#[pyfunction]
#[pyo3(signature = (cfg, out, trials = 100, sensitivity_trials = 5, temps = "-25:60:5", frames_per_temp = 1, shard = (0, 1), renderer = None))]
#[expect(
    clippy::too_many_arguments,
    reason = "a Python function's keyword arguments, one Rust parameter each"
)]
fn budget<'py>(
    py: Python<'py>,
    cfg: &PyConfig,
    out: PathBuf,
    trials: u32,
    sensitivity_trials: u32,
    temps: &str,
    frames_per_temp: u32,
    shard: (u32, u32),
    renderer: Option<&Bound<'py, PyRenderer>>,
) -> PyResult<Bound<'py, PyAny>> {
    let temps_c = starplate::campaign::parse_temps(temps).map_err(py_err)?;
    if !(1..=100_000).contains(&trials) {
        return Err(value_err(format!("`trials` = {trials}: expected 1…100000")));
    }
    if !(1..=1000).contains(&frames_per_temp) {
        return Err(value_err(format!(
            "`frames_per_temp` = {frames_per_temp}: expected 1…1000 star frames a temperature"
        )));
    }
    let shard =
        starplate::batch::Shard::parse(&format!("{}/{}", shard.0, shard.1)).map_err(py_err)?;
    let params = starplate::budget::BudgetParams {
        temps_c,
        trials,
        sensitivity_trials: sensitivity_trials.min(trials),
        star_frames_per_temperature: frames_per_temp,
        shard,
        atlas_cache: AtlasCache::user(),
    };
    let run = |inner: &mut Renderer| {
        starplate::budget::run(inner, &cfg.cfg, &params, &out, |_, _| {})
            .map(|t| starplate::budget::summarise(&t))
    };
    let rep = match renderer {
        Some(r) => {
            let mut r = r.borrow_mut();
            let inner = &mut r.inner;
            py.detach(|| run(inner))
        }
        None => py.detach(|| {
            let (mut inner, _) = Renderer::open(BackendChoice::Auto)?;
            run(&mut inner)
        }),
    }
    .map_err(py_err)?;
    json_to_py(py, &to_json(&rep)?)
}

/// Summarises the budget trials under each of `dirs` (`budget merge`): the same report.
/// `trials`: the count the run was asked for (0…N−1 must all be there).
#[pyfunction]
#[pyo3(signature = (dirs, trials = None))]
fn budget_merge<'py>(
    py: Python<'py>,
    dirs: Vec<PathBuf>,
    trials: Option<u32>,
) -> PyResult<Bound<'py, PyAny>> {
    let rep = py
        .detach(|| {
            starplate::budget::read_trials(&dirs, trials).map(|t| starplate::budget::summarise(&t))
        })
        .map_err(py_err)?;
    json_to_py(py, &to_json(&rep)?)
}

/// Runs a batch job (a `Config` with a `[batch]` table, or its file) into `out`, the CLI's
/// `batch`: shard `(i, n)` renders frames i, i + n, …; `resume` keeps verified frames;
/// `progress(done, total)` is called as frames land. Returns the report (rendered, skipped,
/// retried, seconds). The GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (job, out, shard = (0, 1), resume = false, backend = "auto", atlas_cache = None, progress = None))]
#[expect(
    clippy::too_many_arguments,
    reason = "a Python function's keyword arguments, one Rust parameter each"
)]
fn run_batch<'py>(
    py: Python<'py>,
    job: &Bound<'py, PyAny>,
    out: PathBuf,
    shard: (u32, u32),
    resume: bool,
    backend: &str,
    atlas_cache: Option<&Bound<'py, PyAny>>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let cfg: PyConfig = match job.cast::<PyConfig>() {
        Ok(c) => c.get().clone(),
        Err(_) => PyConfig::from_toml(job)?,
    };
    let (i, n) = shard;
    let shard = Shard::parse(&format!("{i}/{n}")).map_err(py_err)?;
    let choice = parse_backend(backend)?;
    let cache = parse_cache(atlas_cache)?;
    batch::plan(&cfg.cfg).map_err(py_err)?;
    let mut callback_error: Option<PyErr> = None;
    let report = py.detach(|| -> starplate::Result<_> {
        let (mut renderer, _) = Renderer::open(choice)?;
        batch::run(
            &mut renderer,
            || Renderer::open(choice).map(|r| r.0),
            &cfg.cfg,
            &out,
            &batch::RunOptions {
                shard,
                resume,
                faults: Default::default(),
                atlas_cache: cache,
            },
            |e| {
                if let (BatchEvent::Progress { done, total }, Some(cb)) = (&e, &progress) {
                    if callback_error.is_none() {
                        Python::attach(|py| {
                            if let Err(err) = cb.call1(py, (*done, *total)) {
                                callback_error = Some(err);
                            }
                        });
                    }
                }
            },
        )
    });
    let report = report.map_err(py_err)?;
    if let Some(e) = callback_error {
        return Err(e);
    }
    json_to_py(py, &to_json(&report)?)
}

/// Joins the shards' manifests of the batch folder `dir` into `dir/manifest.jsonl`; returns
/// (frames merged, missing frame indices).
#[pyfunction]
#[pyo3(signature = (dir, frames = None))]
fn merge_batch(py: Python<'_>, dir: PathBuf, frames: Option<u32>) -> PyResult<(usize, Vec<u32>)> {
    py.detach(|| batch::merge(&dir, frames)).map_err(py_err)
}

/// Reads a frame file as `starplate centroid` does: FITS (any 2-D integer or float image,
/// tile-compressed too), PNG (8/16-bit grey), EXR or NPY. Returns (image, header): the image a
/// numpy array of shape (height, width), uint16 or float32; the header's GAIN and SATURATE
/// where the file has them.
#[pyfunction]
fn read_frame<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    use starplate::io::read::FrameData;
    let f = py
        .detach(|| starplate::io::read::read_frame(&path))
        .map_err(py_err)?;
    let (w, h) = (f.width, f.height);
    let image = match f.data {
        FrameData::U16(d) => PyArray1::from_vec(py, d).reshape([h, w])?.into_any(),
        FrameData::F32(d) => PyArray1::from_vec(py, d).reshape([h, w])?.into_any(),
    };
    let header = PyDict::new(py);
    if let Some(g) = f.gain_e_per_adu {
        header.set_item("GAIN", g)?;
    }
    if let Some(s) = f.saturate_adu {
        header.set_item("SATURATE", s)?;
    }
    Ok((image, header))
}

/// The starplate version.
#[pyfunction]
fn version() -> String {
    env!("CARGO_PKG_VERSION").to_owned()
}

#[pymodule]
fn _starplate(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyConfig>()?;
    m.add_class::<PyRenderer>()?;
    m.add_class::<PyFrame>()?;
    m.add("GpuError", m.py().get_type::<GpuError>())?;
    m.add_function(wrap_pyfunction!(centroid, m)?)?;
    m.add_function(wrap_pyfunction!(plate, m)?)?;
    m.add_function(wrap_pyfunction!(optics_report, m)?)?;
    m.add_function(wrap_pyfunction!(campaign, m)?)?;
    m.add_function(wrap_pyfunction!(budget, m)?)?;
    m.add_function(wrap_pyfunction!(budget_merge, m)?)?;
    m.add_function(wrap_pyfunction!(run_batch, m)?)?;
    m.add_function(wrap_pyfunction!(merge_batch, m)?)?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    m.add_function(wrap_pyfunction!(read_frame, m)?)?;
    Ok(())
}
