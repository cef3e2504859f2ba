"""starplate from Python: synthetic star-sensor and autocollimator CCD frames of a star-sensor
calibration rig, rendered on the GPU (wgpu: Vulkan, GL) or by the f64 CPU reference, and the
centroider, plate maker, campaign and batch runner that consume them.

Conventions (the library's, DESIGN.md §4): pixel coordinates are 0-based, pixel (i, j) covers
[i-1/2, i+1/2) x [j-1/2, j+1/2), x is the column and y the row; images are numpy arrays of
shape (height, width), row 0 first; FITS pixels are these + 1 (the header's PIXOFFS).

    >>> import starplate
    >>> cfg = starplate.Config.default().replace({"frame.width_px": 512, "frame.height_px": 512})
    >>> r = starplate.Renderer()                 # the adapter is opened once and reused
    >>> f = r.render(cfg, frame=0)
    >>> f.image.shape, f.image.dtype             # ((512, 512), dtype('uint16'))
    >>> stars = starplate.centroid(f.image, gain=f.header["GAIN"], truth=f.truth)
"""

from __future__ import annotations

import os
from typing import Any, Callable, Dict, Iterable, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _starplate
from ._starplate import Config, GpuError, version

__all__ = [
    "Config",
    "Renderer",
    "Frame",
    "GpuError",
    "Centroids",
    "centroid",
    "plate",
    "campaign",
    "budget",
    "budget_merge",
    "optics_report",
    "batch",
    "batch_merge",
    "version",
    "read_frame",
]

def _columns(rows: Sequence[Mapping[str, Any]], order: Sequence[str]) -> Dict[str, np.ndarray]:
    """The truth rows as numpy columns: `id` int64, `hip` int64 (-1 where a row is no catalogue
    star), numeric columns float64 (NaN where a row leaves them empty), the others str ("" where
    empty: placement, filter, injected, the ;-separated lists)."""
    out: Dict[str, np.ndarray] = {}
    for name in order:
        values = [r.get(name) for r in rows]
        numeric = all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))
                      for v in values)
        if name == "id":
            out[name] = np.array(values, dtype=np.int64)
        elif name == "hip" and numeric:
            out[name] = np.array([-1 if v is None else v for v in values], dtype=np.int64)
        elif numeric and any(v is not None for v in values):
            out[name] = np.array([np.nan if v is None else v for v in values], dtype=np.float64)
        elif numeric:
            out[name] = np.full(len(values), np.nan)
        else:
            out[name] = np.array(["" if v is None else str(v) for v in values], dtype=str)
    return out


class Frame:
    """One rendered view of a frame.

    Attributes:
        image: ADU, numpy uint16 of shape (height, width), row 0 first.
        expected: the noiseless expected image, electrons, float32 of shape (height, width).
        truth: the truth table as a dict of numpy columns (the truth CSV's columns: id, x_px,
            y_px [px], mag, electrons_e, electrons_in_frame_e [e-], sigma_px [px], placement,
            and for sky scenes hip, ra_deg, dec_deg [deg, ICRS at the epoch], epoch_jyear, ...).
        header: the FITS header's cards as a dict (key -> value).
        view: "star-sensor", "autocollimator" or "x-ccd".
        frame: the frame index.
    """

    __slots__ = ("_native", "_truth", "_header")

    def __init__(self, native: "_starplate.Frame"):
        self._native = native
        self._truth: Optional[Dict[str, np.ndarray]] = None
        self._header: Optional[Dict[str, Any]] = None

    @property
    def image(self) -> np.ndarray:
        return self._native.image

    @property
    def expected(self) -> Optional[np.ndarray]:
        return self._native.expected

    @property
    def view(self) -> str:
        return self._native.view

    @property
    def frame(self) -> int:
        return self._native.frame

    @property
    def truth(self) -> Dict[str, np.ndarray]:
        if self._truth is None:
            order, rows = self._native.truth_rows()
            if not order:
                order = ["id", "x_px", "y_px", "mag", "electrons_e", "electrons_in_frame_e",
                         "sigma_px", "placement"]
            self._truth = _columns(rows, order)
        return self._truth

    def truth_frame(self):
        """The truth table as a pandas DataFrame (needs pandas)."""
        import pandas as pd  # optional dependency

        return pd.DataFrame(self.truth)

    @property
    def view_truth(self) -> Dict[str, Any]:
        """The view's own truth: the rotations m, s, b, the prisms' returns, the PSF model."""
        return self._native.view_truth()

    @property
    def header(self) -> Dict[str, Any]:
        if self._header is None:
            self._header = {k: v for k, v, _ in self._native.header_cards()}
        return self._header

    def header_cards(self):
        """The FITS header as (key, value, comment) in the file's order."""
        return self._native.header_cards()

    def wcs_header(self) -> Dict[str, Any]:
        """The celestial WCS cards (what ``astropy.wcs.WCS`` takes), with NAXIS1/NAXIS2; empty
        for a frame without one (not a sky scene, or not the star-sensor view)."""
        h = self.header
        if "CTYPE1" not in h:
            return {}
        keep = ("NAXIS", "NAXIS1", "NAXIS2", "WCSAXES", "CTYPE1", "CTYPE2", "CUNIT1", "CUNIT2",
                "RADESYS", "CRPIX1", "CRPIX2", "CRVAL1", "CRVAL2", "CD1_1", "CD1_2", "CD2_1",
                "CD2_2", "A_ORDER", "B_ORDER", "DATE-OBS", "MJD-OBS", "EPOCH")
        return {k: v for k, v in h.items()
                if k in keep or k.startswith("A_") or k.startswith("B_")}

    def write(self, dir: Union[str, os.PathLike], formats: Optional[Iterable[str]] = None):
        """Writes the frame's files into `dir`: `formats` of "fits", "png16", "exr", "npy",
        "preview" (default fits, png16, exr, as `starplate render`), and always the truth CSV
        and JSON; each file atomically. Returns the paths written."""
        return self._native.write(os.fspath(dir), None if formats is None else list(formats))

    def __repr__(self) -> str:
        h, w = self.image.shape
        return f"starplate.Frame(view={self.view!r}, frame={self.frame}, {w}x{h} px, " \
               f"{len(self.truth['id'])} truth rows)"


class Renderer:
    """A renderer on one backend, opened once and reused.

    Args:
        backend: "auto" (the first GPU adapter, Vulkan then GL, else the CPU reference with a
            RuntimeWarning), "vulkan", "gl" or "cpu" (the f64 reference).
        atlas_cache: where PSF atlases are kept: a folder, "off" or False (default: the user's
            cache, as the CLI's).

    Raises GpuError when an explicit GPU backend has no adapter.
    """

    def __init__(self, backend: str = "auto", atlas_cache=None):
        self._native = _starplate.Renderer(backend, atlas_cache)

    @property
    def adapter(self) -> str:
        return self._native.adapter

    @property
    def backend(self) -> str:
        return self._native.backend

    def render(self, cfg: Config, frame: int = 0, view: str = "star-sensor",
               expected: bool = True) -> Frame:
        """Renders view `view` of frame `frame` of `cfg`, byte for byte the CLI's frame of the
        same configuration and seed; `expected=False` skips the noiseless image's readback
        (`Frame.expected` is then None, and `write` cannot write an EXR). The GIL is released
        while it renders."""
        return Frame(self._native.render(cfg, frame, view, expected))

    def render_views(self, cfg: Config, frame: int = 0,
                     expected: bool = True) -> Dict[str, Frame]:
        """The rig's three views of frame `frame` from one truth, by name: "star-sensor",
        "autocollimator", "x-ccd"."""
        return {k: Frame(v) for k, v in self._native.render_views(cfg, frame, expected).items()}

    def __repr__(self) -> str:
        return repr(self._native)


#: The fields of `centroid`'s structured array: position [px], flux and local background
#: [ADU], SNR, FWHM [px], 1-sigma uncertainties [px], above-threshold area [px], peak [ADU],
#: flags (detect::FLAG_* bits).
CENTROID_DTYPE = np.dtype([
    ("x", "f8"), ("y", "f8"), ("flux", "f8"), ("background", "f8"), ("snr", "f8"),
    ("fwhm_px", "f8"), ("sigma_x_px", "f8"), ("sigma_y_px", "f8"), ("area_px", "i8"),
    ("peak", "f8"), ("flags", "u4"),
])


class Centroids(np.ndarray):
    """`centroid`'s result: a structured numpy array (CENTROID_DTYPE) with the frame's
    `background_adu`, `noise_adu`, `rejected_point_like`, `timings` and, when scored against
    truth, `match` (matched, truth_count, completeness, false_positives, rms and bias of x and y
    [px]) as attributes."""

    background_adu: float
    noise_adu: float
    rejected_point_like: int
    timings: Dict[str, float]
    match: Optional[Dict[str, Any]]

    def __getitem__(self, key):
        # A column or a reduction is a plain array; rows and slices keep the attributes.
        out = super().__getitem__(key)
        if isinstance(out, np.ndarray) and out.dtype.names is None:
            return out.view(np.ndarray)
        return out

    def __array_finalize__(self, obj):
        for name in ("background_adu", "noise_adu", "rejected_point_like", "timings", "match"):
            setattr(self, name, getattr(obj, name, None))


def _as_pixels(image) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim != 2:
        raise ValueError(f"`image`: expected a 2-D array, got shape {a.shape}")
    if a.dtype == np.uint16 or a.dtype == np.float32:
        return np.ascontiguousarray(a)
    if a.dtype.kind in "ub" or (a.dtype.kind == "i" and a.size and a.min() >= 0
                                 and a.max() <= 65535):
        return np.ascontiguousarray(a, dtype=np.uint16)
    if a.dtype.kind in "iuf":
        return np.ascontiguousarray(a, dtype=np.float32)
    raise ValueError(f"`image`: expected an integer or float array, got dtype {a.dtype}")


def _truth_columns(truth) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if isinstance(truth, Frame):
        truth = truth.truth
    # A dict of columns, a pandas DataFrame and a structured array all index by column name.
    def get(k):
        return truth[k]

    x = np.ascontiguousarray(get("x_px"), dtype=np.float64)
    y = np.ascontiguousarray(get("y_px"), dtype=np.float64)
    try:
        ids = np.ascontiguousarray(get("id"), dtype=np.uint32)
    except (KeyError, ValueError, IndexError):
        ids = np.arange(len(x), dtype=np.uint32)
    try:
        outside = np.ascontiguousarray(np.asarray(get("placement")) == "outside", dtype=bool)
    except (KeyError, ValueError, IndexError):
        outside = np.zeros(len(x), dtype=bool)
    return ids, x, y, outside


def centroid(image, method: str = "gauss", gain: Optional[float] = None,
             saturation: Optional[float] = None, psf_sigma: Optional[float] = None,
             detect: str = "matched", threshold_sigma: float = 5.0, min_area: int = 2,
             min_star_sigma: float = 0.5, tile: int = 64, truth=None,
             gate: float = 2.0) -> Centroids:
    """Detects and measures the stars of a 2-D image, as `starplate centroid` does.

    Args:
        image: any 2-D integer or float array (ADU), row 0 first.
        method: "cog", "iwc", "gauss" (Gaussian fit) or "psf".
        gain: e-/ADU, for the shot noise in the SNR and the uncertainties (None: background
            noise only).
        saturation: ADU at and above which a pixel is saturated.
        psf_sigma: the PSF's sigma [px] when known (estimated per star otherwise).
        detect: "matched" (matched filter) or "raw" (raw pixels above threshold).
        threshold_sigma: detection threshold, sigma of the thresholded image's noise.
        min_area: smallest detection of detect="raw" [px].
        min_star_sigma: the sharpest star kept [px]; sharper sources are hot pixels or cosmics.
        tile: background tile side [px].
        truth: a Frame, its `.truth` dict, a pandas DataFrame or a structured array with x_px,
            y_px (and id, placement): the stars are then matched within `gate` px and scored.

    Returns a `Centroids` structured array (x, y, flux, snr, flags, sigma_x_px, ...).
    """
    pixels = _as_pixels(image)
    t = None if truth is None else _truth_columns(truth)
    r = _starplate.centroid(pixels, method, gain, saturation, psf_sigma, detect,
                            float(threshold_sigma), int(min_area), float(min_star_sigma),
                            int(tile), t, float(gate))
    stars = r["stars"]
    out = np.array([tuple(s[n] for n in CENTROID_DTYPE.names) for s in stars],
                   dtype=CENTROID_DTYPE).view(Centroids)
    out.background_adu = r["background_adu"]
    out.noise_adu = r["noise_adu"]
    out.rejected_point_like = r["rejected_point_like"]
    out.timings = r["timings"]
    out.match = r.get("match")
    return out


def plate(ra_deg: float = 0.0, dec_deg: float = 0.0, roll_deg: float = 0.0,
          mag_limit: float = 6.5, field_deg: float = 12.0, epoch_jyear: float = 1991.25,
          focal_length_mm: float = 1122.5, pinhole_um: float = 25.0,
          min_separation_mm: float = 0.25, merge: bool = True,
          quaternion: Optional[Sequence[float]] = None,
          out: Optional[Union[str, os.PathLike]] = None) -> Dict[str, Any]:
    """The star plate for an attitude (`starplate plate`): the Hipparcos stars of
    V <= mag_limit in a square field of field_deg [deg] at epoch_jyear [Julian years], drilled
    at f*tan(theta) through a collimator of focal_length_mm. Returns the attitude, "stars",
    "pinholes" (the plate CSV's rows: x_mm, y_mm [mm], ...), "merged" and "dropped" HIP pairs;
    `out` also writes the plate CSV."""
    q = None if quaternion is None else [float(v) for v in quaternion]
    if q is not None and len(q) != 4:
        raise ValueError("`quaternion` takes four numbers, q0,q1,q2,q3 (scalar first)")
    return _starplate.plate(ra_deg, dec_deg, roll_deg, mag_limit, field_deg, epoch_jyear,
                            focal_length_mm, pinhole_um, min_separation_mm, merge, q,
                            None if out is None else os.fspath(out))


def optics_report(cfg: Config, out: Optional[Union[str, os.PathLike]] = None) -> Dict[str, Any]:
    """The collimator's optics report (`starplate optics report --json`): per field the
    wavefront PV/RMS [waves], Strehl, MTF at 38 lp/mm, EE80 radius [um], distortion [um].
    `out` also writes its files."""
    return _starplate.optics_report(cfg, None if out is None else os.fspath(out))


def campaign(cfg: Config, temps: Union[str, Sequence[float]], frames_per_temp: int = 16,
             renderer: Optional[Renderer] = None) -> Dict[str, Any]:
    """The thermal campaign (`starplate campaign --json`): `temps` [deg C] as a list or
    "-25:60:5", `frames_per_temp` star frames at each. Returns "rates" (s, s(x)b, b and their
    truths, arcsec/deg C), "temperatures", "adapter", "elapsed_s"."""
    native = None if renderer is None else renderer._native
    if not isinstance(temps, str):
        temps = [float(t) for t in temps]
    return _starplate.campaign(cfg, temps, int(frames_per_temp), native)


def budget(cfg: Config, out: Union[str, os.PathLike], trials: int = 100,
           sensitivity_trials: int = 5, temps: str = "-25:60:5", frames_per_temp: int = 1,
           shard: Tuple[int, int] = (0, 1), renderer: Optional[Renderer] = None
           ) -> Dict[str, Any]:
    """The Monte Carlo error budget (`starplate budget --json`): `trials` campaigns with the
    [budget] effects drawn per trial, one file each under `out`/trials (a rerun keeps them);
    the first `sensitivity_trials` also run each effect alone and all but it. `shard` (i, n)
    runs trials i, i+n, ... (the report then covers that shard; `budget_merge` joins shards).
    Returns "trials", "rates" (mean, sigma, p95 |error| per range, axis and quantity
    [arcsec/deg C]), "sensitivity", "meets_0_02", "dominant_effect",
    "noise_only_sigma_arcsec_per_c", "elapsed_s"."""
    native = None if renderer is None else renderer._native
    i, n = shard
    return _starplate.budget(cfg, os.fspath(out), int(trials), int(sensitivity_trials),
                             str(temps), int(frames_per_temp), (int(i), int(n)), native)


def budget_merge(dirs: Sequence[Union[str, os.PathLike]],
                 trials: Optional[int] = None) -> Dict[str, Any]:
    """Summarises the budget trials under each of `dirs` (`starplate budget merge`); with
    `trials`, trials 0..trials-1 must all be there."""
    return _starplate.budget_merge([os.fspath(d) for d in dirs],
                                   None if trials is None else int(trials))


def batch(job: Union[Config, str, os.PathLike], out: Union[str, os.PathLike],
          shard: Tuple[int, int] = (0, 1), resume: bool = False, backend: str = "auto",
          atlas_cache=None, progress: Optional[Callable[[int, int], None]] = None
          ) -> Dict[str, Any]:
    """Runs a batch job (a Config with a [batch] table, or its TOML file) into `out`, as
    `starplate batch`: shard (i, n) renders frames i, i+n, ...; `resume` keeps verified frames;
    `progress(done, total)` is called as frames land (an exception it raises is re-raised when
    the run ends). Returns {"rendered", "skipped", "retried", "seconds"}."""
    if not isinstance(job, Config):
        job = os.fspath(job)
    i, n = shard
    return _starplate.run_batch(job, os.fspath(out), (int(i), int(n)), resume, backend,
                                atlas_cache, progress)


def read_frame(path: Union[str, os.PathLike]) -> Tuple[np.ndarray, Dict[str, float]]:
    """Reads a frame file as `starplate centroid` does (FITS, PNG, EXR, NPY): (image of shape
    (height, width), uint16 or float32; header with GAIN [e-/ADU] and SATURATE [ADU] where the
    file has them). Raises FileNotFoundError, or ValueError naming the file for a bad one."""
    return _starplate.read_frame(os.fspath(path))


def batch_merge(dir: Union[str, os.PathLike], frames: Optional[int] = None):
    """Joins a batch folder's shard manifests into dir/manifest.jsonl (`starplate batch
    merge`); returns (frames merged, missing frame indices)."""
    return _starplate.merge_batch(os.fspath(dir), frames)
