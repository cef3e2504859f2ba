//! The PSF atlas: polychromatic PSFs of the star sensor looking through the collimator, on a
//! grid of field nodes, each cut to a square footprint, oversampled per detector pixel and
//! stored as a summed-area table so that the star pass integrates it exactly over any pixel at
//! any sub-pixel position.
//!
//! **The model.** A star at sensor field angle (θx, θy) is a collimated
//! beam leaving the collimator at the same angle. The sensor's entrance pupil (diameter D_s)
//! takes a sub-aperture of that beam: in the collimator's normalised pupil coordinates its
//! radius is D_s/D_c and its centre sits at Δz·(tan θx, tan θy)/R_c, where Δz is the distance
//! of the sensor's pupil from the collimator's exit pupil (0 by default: the design puts the
//! sensor's pupil at the exit pupil, 400 mm out, and every field's beam then fills the same
//! central disk). The wavefront the sensor sees is the collimator's over that sub-aperture plus
//! the sensor lens's own terms (and its deliberate defocus, Z4) over its own pupil. Vignetting
//! is not modelled: a sub-aperture that leaves the collimator's pupil is refused.
//!
//! **Sampling.** The PSF is computed on a fine grid Δx_f = p/(o·k) (p the pixel pitch, o the
//! oversampling, k the smallest integer making Δx_f ≤ λ_min·F#/2, Nyquist), binned k × k to
//! the atlas grid Δx = p/o, cut to S = footprint·o samples a side around the chief ray and
//! renormalised to unit sum (the wings beyond the footprint are put back inside it: flux is
//! conserved; the default 12-px footprint holds all but ~1 % of an f/1.8 Airy pattern).
//!
//! **Interpolation.** Between nodes, bilinear in field angle (continuous across nodes); within
//! a node, the summed-area table evaluated bilinearly, which is the exact integral of the
//! cell-constant atlas PSF over the pixel's rectangle.

use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::model::star::StarOnDetector;
use crate::optics::field::FieldTable;
use crate::optics::geometry::Camera;
use crate::optics::psf::{self, Band, Grid, System};
use crate::optics::pupil::{Aperture, PupilWavefront};
use crate::optics::zernike::Wavefront;

/// What an atlas is built from.
#[derive(Clone, Debug)]
pub struct AtlasSpec {
    /// The star sensor's lens: focal length and entrance pupil.
    pub sensor: System,
    /// The sensor lens's own wavefront (defocus included).
    pub sensor_wavefront: Wavefront,
    /// The collimator's wavefront over the field, and its pupil diameter (mm); `None`: the
    /// sensor alone (a sky scene, or a perfect collimator).
    pub collimator: Option<(FieldTable, f64)>,
    /// Distance of the sensor's pupil from the collimator's exit pupil, mm.
    pub pupil_offset_mm: f64,
    /// Spectral bands (their wavelengths; each colour has its own weights).
    pub bands: Vec<Band>,
    /// The PSF's colours, sorted by rms wavelength: a star is drawn with the blend of the two
    /// around its own ([`Atlas::colour_weights`]). At least one.
    pub colours: Vec<AtlasColour>,
    /// The rms wavelength of the reference spectrum, nm: the colour of a star without its own
    /// (random and list scenes).
    pub reference_colour_nm: f64,
    /// Pixel pitch, µm.
    pub pixel_pitch_um: f64,
    /// The detector's rotation about the boresight, rad (`sensor.rotation_deg`). The nodes
    /// and the PSF images are in the detector's axes: the sensor lens's own terms turn with
    /// it, the collimator's (a rig-frame wavefront) are turned by −ρ into them.
    pub rotation_rad: f64,
    /// Frame size, px (the principal point is its centre, ((W−1)/2, (H−1)/2)).
    pub width_px: u32,
    /// Frame height, px.
    pub height_px: u32,
    /// Field nodes across x and y (≥ 2 each), spanning the frame's field.
    pub nodes: [usize; 2],
    /// Atlas samples per pixel.
    pub oversample: usize,
    /// Footprint side, px.
    pub footprint_px: usize,
    /// FFT side of the fine grid.
    pub grid_n: usize,
    /// The star plate's pinhole as the sensor sees it: a uniform disk of this diameter in the
    /// sensor's focal plane (d·f_s/f_c), µm; 0: a point source.
    pub pinhole_um: f64,
}

/// One colour of the atlas: the photon weight of each band, and the rms wavelength of the
/// detected photons it stands for (`sky::photometry::rms_wavelength_nm`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AtlasColour {
    /// What it is (e.g. `black body 5800 K`).
    pub label: String,
    /// rms wavelength, nm.
    pub rms_wavelength_nm: f64,
    /// One weight a band (unit sum).
    pub weights: Vec<f64>,
}

/// A built atlas.
#[derive(Clone, Debug)]
pub struct Atlas {
    /// Unique per build (the GPU caches the uploaded table by it).
    pub id: u64,
    /// Nodes across x and y.
    pub nodes: [usize; 2],
    /// Field half-angles the nodes span, rad (tan of them, in fact: nodes are uniform in
    /// tan θ, the detector's own coordinate).
    pub half_tan: [f64; 2],
    /// Principal point, px.
    pub centre_px: [f64; 2],
    /// Pixel pitch over focal length (tan θ per px).
    pub tan_per_px: f64,
    /// Samples per pixel.
    pub oversample: usize,
    /// Samples a side (footprint × oversample).
    pub side: usize,
    /// Coordinate, px relative to the star, of the table's index-0 edge:
    /// −(side/2 + 1/(2k))/oversample (the fine grid's samples are centred on the chief ray,
    /// so k × k bins start half a fine sample off it).
    pub origin_px: f64,
    /// Summed-area tables, (side + 1)² per node and colour: node (i, j) of colour c at index
    /// c·nodes_x·nodes_y + j·nodes_x + i.
    pub sat: Vec<f64>,
    /// The colours' rms wavelengths, nm, ascending.
    pub colour_nm: Vec<f64>,
    /// The reference spectrum's, nm (stars without a colour).
    pub reference_colour_nm: f64,
    /// The camera that turns a star's pixel into its field tangents, in the detector's axes,
    /// for the node weights (built: the centred ideal camera of `centre_px` and `tan_per_px`;
    /// `render::build_atlas` sets the configuration's, with its principal point and
    /// distortion).
    pub camera: Camera,
}

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// A fresh atlas id (each built or loaded atlas has its own: the GPU caches its upload by it).
pub fn next_id() -> u64 {
    NEXT_ID.fetch_add(1, Ordering::Relaxed)
}

impl AtlasSpec {
    /// Fine-grid binning factor k and the fine grid.
    pub fn fine_grid(&self) -> Result<(usize, Grid)> {
        let min_nm = self
            .bands
            .iter()
            .map(|b| b.wavelength_nm)
            .fold(f64::INFINITY, f64::min);
        let nyquist_um = 0.5 * min_nm * 1e-3 * self.sensor.f_number();
        let k = (self.pixel_pitch_um / (self.oversample as f64 * nyquist_um))
            .ceil()
            .max(1.0) as usize;
        let grid = Grid {
            n: self.grid_n,
            step_um: self.pixel_pitch_um / (self.oversample * k) as f64,
        };
        if self.footprint_px * self.oversample * k > self.grid_n {
            return Err(Error::Invalid {
                key: "optics.atlas.grid_n".into(),
                message: format!(
                    "{} fine samples cannot hold a {}-px footprint at {} × {} samples per px",
                    self.grid_n, self.footprint_px, self.oversample, k
                ),
            });
        }
        Ok((k, grid))
    }

    /// Tangent of the field half-angles the nodes span: the frame's edges.
    pub fn half_tan(&self) -> [f64; 2] {
        let t = self.pixel_pitch_um * 1e-3 / self.sensor.focal_length_mm;
        [
            0.5 * f64::from(self.width_px) * t,
            0.5 * f64::from(self.height_px) * t,
        ]
    }

    /// Field tangents of node (i, j) in the detector's axes (along its columns and rows).
    pub fn node_tan(&self, i: usize, j: usize) -> [f64; 2] {
        let h = self.half_tan();
        let f = |k: usize, n: usize, h: f64| -h + 2.0 * h * k as f64 / (n - 1) as f64;
        [f(i, self.nodes[0], h[0]), f(j, self.nodes[1], h[1])]
    }

    /// The pupil wavefront of node (i, j), in the detector's axes; checks the sub-aperture
    /// stays in the beam. The node's tangents (u, v) are the rig frame's (t_y, t_z) turned by
    /// the detector's rotation ρ ([`crate::optics::geometry`]), so the collimator's wavefront
    /// is looked up at the rig-frame field and turned by −ρ, and the sub-aperture's centre is
    /// Δz·(u, v)/R_c in the detector's axes.
    pub fn view(&self, i: usize, j: usize) -> Result<PupilWavefront> {
        let [u, v] = self.node_tan(i, j);
        let Some((table, diameter_mm)) = &self.collimator else {
            return Ok(PupilWavefront::from(&self.sensor_wavefront));
        };
        let (sr, cr) = self.rotation_rad.sin_cos();
        let (tx, ty) = (cr * u - sr * v, sr * u + cr * v);
        let rc = 0.5 * diameter_mm;
        let scale = self.sensor.aperture.diameter_mm / diameter_mm;
        let offset = [self.pupil_offset_mm * u / rc, self.pupil_offset_mm * v / rc];
        if scale + offset[0].hypot(offset[1]) > 1.0 + 1e-12 {
            return Err(Error::Invalid {
                key: "optics.atlas.pupil_offset_mm".into(),
                message: format!(
                    "the sensor's {} mm pupil leaves the collimator's {diameter_mm} mm beam at field ({:.3}°, {:.3}°): vignetting is not modelled",
                    self.sensor.aperture.diameter_mm,
                    tx.atan().to_degrees(),
                    ty.atan().to_degrees()
                ),
            });
        }
        Ok(PupilWavefront {
            own: self.sensor_wavefront.clone(),
            outer: table
                .at(tx.atan().to_degrees(), ty.atan().to_degrees())
                .rotated(-self.rotation_rad),
            sub_scale: scale,
            sub_offset: offset,
        })
    }

    /// Every node's view, node (i, j) at index j·nodes_x + i.
    pub fn views(&self) -> Result<Vec<PupilWavefront>> {
        let mut v = Vec::new();
        for j in 0..self.nodes[1] {
            for i in 0..self.nodes[0] {
                v.push(self.view(i, j)?);
            }
        }
        Ok(v)
    }

    /// Each colour's band weights.
    pub fn colour_weights(&self) -> Vec<Vec<f64>> {
        self.colours.iter().map(|c| c.weights.clone()).collect()
    }

    /// Builds the atlas on the CPU (f64, rustfft): the reference of the GPU build.
    pub fn build_cpu(&self) -> Result<Atlas> {
        let (_, grid) = self.fine_grid()?;
        let views = self.views()?;
        let weights = self.colour_weights();
        let per_view: Vec<Vec<Vec<f64>>> = views
            .par_iter()
            .map(|v| psf::polychromatic_colours(&self.sensor, v, &self.bands, &weights, grid))
            .collect::<Result<_>>()?;
        self.from_fine(&colour_major(per_view))
    }

    /// Bins, cuts and integrates fine-grid PSFs (one per colour and node, colour-major: colour
    /// c's node n at c·nodes + n, nodes in [`Self::views`] order), after convolving them with
    /// the pinhole's disk.
    pub fn from_fine(&self, fine: &[Vec<f64>]) -> Result<Atlas> {
        let (k, grid) = self.fine_grid()?;
        let nodes = self.nodes[0] * self.nodes[1];
        if fine.len() != nodes * self.colours.len() {
            return Err(Error::Invalid {
                key: "optics.atlas".into(),
                message: format!(
                    "{} fine PSFs for {nodes} nodes × {} colours",
                    fine.len(),
                    self.colours.len()
                ),
            });
        }
        let n = grid.n;
        let convolved: Vec<Vec<f64>>;
        let fine = if self.pinhole_um > 0.0 {
            let h = disk_transfer(grid, self.pinhole_um);
            // Two PSFs a transform ([`convolve_disk_pair`]), in order.
            convolved = fine
                .par_chunks(2)
                .flat_map_iter(|pair| {
                    let (a, b) =
                        convolve_disk_pair(&pair[0], pair.get(1).map(|v| &v[..]), grid, &h);
                    std::iter::once(a).chain(b)
                })
                .collect();
            &convolved[..]
        } else {
            fine
        };
        let side = self.footprint_px * self.oversample;
        let s0 = n / 2 - side * k / 2;
        let stride = side + 1;
        let mut sat = vec![0.0; fine.len() * stride * stride];
        for (node, p) in fine.iter().enumerate() {
            let mut cells = vec![0.0; side * side];
            for (c, cell) in cells.iter_mut().enumerate() {
                let (cy, cx) = (c / side, c % side);
                let mut s = 0.0;
                for a in 0..k {
                    let row = &p[(s0 + cy * k + a) * n..];
                    s += row[s0 + cx * k..s0 + cx * k + k].iter().sum::<f64>();
                }
                *cell = s;
            }
            let total: f64 = cells.iter().sum();
            let t = &mut sat[node * stride * stride..(node + 1) * stride * stride];
            for y in 0..side {
                let mut run = 0.0;
                for x in 0..side {
                    run += cells[y * side + x] / total;
                    t[(y + 1) * stride + x + 1] = t[y * stride + x + 1] + run;
                }
            }
        }
        Ok(Atlas {
            id: next_id(),
            nodes: self.nodes,
            half_tan: self.half_tan(),
            centre_px: [
                0.5 * (f64::from(self.width_px) - 1.0),
                0.5 * (f64::from(self.height_px) - 1.0),
            ],
            tan_per_px: self.pixel_pitch_um * 1e-3 / self.sensor.focal_length_mm,
            camera: Camera::centred(
                self.sensor.focal_length_mm,
                self.pixel_pitch_um,
                self.width_px,
                self.height_px,
            ),
            oversample: self.oversample,
            side,
            origin_px: -((side / 2) as f64 + 0.5 / k as f64) / self.oversample as f64,
            sat,
            colour_nm: self.colours.iter().map(|c| c.rms_wavelength_nm).collect(),
            reference_colour_nm: self.reference_colour_nm,
        })
    }
}

/// Per-view, per-colour PSFs (`[view][colour]`) reordered colour-major, as
/// [`AtlasSpec::from_fine`] takes them.
pub fn colour_major<T>(per_view: Vec<Vec<T>>) -> Vec<T> {
    let k = per_view.first().map_or(0, Vec::len);
    let mut cols: Vec<Vec<T>> = (0..k).map(|_| Vec::with_capacity(per_view.len())).collect();
    for v in per_view {
        for (c, p) in v.into_iter().enumerate() {
            cols[c].push(p);
        }
    }
    cols.into_iter().flatten().collect()
}

/// Bilinear node weights of a star: the lower-left node (i, j) and the fractions (fx, fy).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeWeights {
    /// Lower-left node, x.
    pub i: usize,
    /// Lower-left node, y.
    pub j: usize,
    /// Fraction towards node i + 1.
    pub fx: f64,
    /// Fraction towards node j + 1.
    pub fy: f64,
}

impl Atlas {
    /// Samples of the footprint per px.
    pub fn footprint_px(&self) -> f64 {
        self.side as f64 / self.oversample as f64
    }

    /// Node weights of a star at (x, y) px (clamped to the node grid): its field tangents in
    /// the detector's axes through [`Atlas::camera`].
    pub fn node_weights(&self, x_px: f64, y_px: f64) -> NodeWeights {
        let g = |t: f64, h: f64, n: usize| {
            let u = ((t + h) / (2.0 * h) * (n - 1) as f64).clamp(0.0, (n - 1) as f64);
            let u = if u.is_finite() { u } else { 0.0 };
            let i = (u.floor() as usize).min(n - 2);
            (i, u - i as f64)
        };
        let (u, v) = self.camera.detector_tangents(x_px, y_px);
        let (i, fx) = g(u, self.half_tan[0], self.nodes[0]);
        let (j, fy) = g(v, self.half_tan[1], self.nodes[1]);
        NodeWeights { i, j, fx, fy }
    }

    /// The colour blend of a star of rms wavelength `colour_nm` (`None`: the reference
    /// spectrum's): the lower colour c and the fraction f towards c + 1, linear in the rms
    /// wavelength, clamped to the colours' range (f = 0 beyond either end).
    pub fn colour_weights(&self, colour_nm: Option<f64>) -> (usize, f64) {
        let l = colour_nm.unwrap_or(self.reference_colour_nm);
        let c = &self.colour_nm;
        if c.len() < 2 || !l.is_finite() || l <= c[0] {
            return (0, 0.0);
        }
        if l >= c[c.len() - 1] {
            return (c.len() - 1, 0.0);
        }
        let k = c
            .windows(2)
            .position(|w| l < w[1])
            .expect("l lies inside the colours' range");
        (k, (l - c[k]) / (c[k + 1] - c[k]))
    }

    /// Field nodes a colour (the tables of colour c start at c times this).
    pub fn nodes_per_colour(&self) -> usize {
        self.nodes[0] * self.nodes[1]
    }

    /// ∫ of node `node`'s PSF over [0, tx) × [0, ty) in table units (bilinear in the SAT).
    pub fn integral(&self, node: usize, tx: f64, ty: f64) -> f64 {
        let s = self.side as f64;
        let (tx, ty) = (tx.clamp(0.0, s), ty.clamp(0.0, s));
        let stride = self.side + 1;
        let (x0, y0) = (
            (tx.floor() as usize).min(self.side - 1),
            (ty.floor() as usize).min(self.side - 1),
        );
        let (ax, ay) = (tx - x0 as f64, ty - y0 as f64);
        let t = &self.sat[node * stride * stride..];
        let at = |x: usize, y: usize| t[y * stride + x];
        (1.0 - ay) * ((1.0 - ax) * at(x0, y0) + ax * at(x0 + 1, y0))
            + ay * ((1.0 - ax) * at(x0, y0 + 1) + ax * at(x0 + 1, y0 + 1))
    }
}

/// The CPU twin of `shaders/star_atlas.wgsl`: expected electrons per pixel with every star
/// drawn through the atlas in its colour (each star's σ is ignored).
pub fn render_expected(
    atlas: &Atlas,
    width: u32,
    height: u32,
    stars: &[StarOnDetector],
) -> Vec<f64> {
    let w = width as usize;
    let mut image = vec![0.0; w * height as usize];
    let origin = atlas.origin_px;
    let os = atlas.oversample as f64;
    for star in stars {
        let Some(b) = footprint(atlas, star, width, height) else {
            continue;
        };
        let nw = atlas.node_weights(star.x_px, star.y_px);
        let nx = atlas.nodes[0];
        let (colour, fc) = atlas.colour_weights(star.colour_nm);
        let field = [
            (nw.j * nx + nw.i, (1.0 - nw.fx) * (1.0 - nw.fy)),
            (nw.j * nx + nw.i + 1, nw.fx * (1.0 - nw.fy)),
            (nw.j * nx + nx + nw.i, (1.0 - nw.fx) * nw.fy),
            (nw.j * nx + nx + nw.i + 1, nw.fx * nw.fy),
        ];
        // The four field nodes of the star's colour, and of the next when it blends.
        let stride = atlas.nodes_per_colour();
        let mut corners: Vec<(usize, f64)> = field
            .iter()
            .map(|&(n, w)| (colour * stride + n, (1.0 - fc) * w))
            .collect();
        if fc > 0.0 {
            corners.extend(
                field
                    .iter()
                    .map(|&(n, w)| ((colour + 1) * stride + n, fc * w)),
            );
        }
        for row in b[1]..=b[3] {
            let y0 = ((row as f64 - 0.5 - star.y_px) - origin) * os;
            let y1 = y0 + os;
            for col in b[0]..=b[2] {
                let x0 = ((col as f64 - 0.5 - star.x_px) - origin) * os;
                let x1 = x0 + os;
                let mut v = 0.0;
                for &(node, wgt) in &corners {
                    let r = atlas.integral(node, x1, y1)
                        - atlas.integral(node, x0, y1)
                        - atlas.integral(node, x1, y0)
                        + atlas.integral(node, x0, y0);
                    v += wgt * r;
                }
                image[row as usize * w + col as usize] += star.electrons_e * v;
            }
        }
    }
    image
}

/// The pixels a star's footprint touches, [x0, y0, x1, y1] inclusive, clipped; `None` if
/// it misses the frame.
pub fn footprint(
    atlas: &Atlas,
    star: &StarOnDetector,
    width: u32,
    height: u32,
) -> Option<[i64; 4]> {
    let o = atlas.origin_px;
    let f = atlas.footprint_px();
    let pix = |p: f64| (p + 0.5).floor() as i64;
    let b = [
        pix(star.x_px + o).max(0),
        pix(star.y_px + o).max(0),
        pix(star.x_px + o + f).min(i64::from(width) - 1),
        pix(star.y_px + o + f).min(i64::from(height) - 1),
    ];
    (b[0] <= b[2] && b[1] <= b[3]).then_some(b)
}

/// A clear circular pupil of `diameter_mm`, for specs built in code.
pub fn circular(focal_length_mm: f64, diameter_mm: f64) -> System {
    System {
        focal_length_mm,
        aperture: Aperture::circular(diameter_mm),
        reference_wavelength_nm: 632.8,
    }
}

/// `psf` (n × n on `grid`) convolved with a uniform disk of diameter `d_um`: its spectrum times
/// the disk's transfer function 2·J1(π·d·ν)/(π·d·ν) (circular convolution; the disk is a few
/// samples wide against a grid of hundreds).
pub fn convolve_disk(psf: &[f64], grid: Grid, d_um: f64) -> Vec<f64> {
    convolve_disk_pair(psf, None, grid, &disk_transfer(grid, d_um)).0
}

/// The disk's transfer function 2·J1(π·d·ν)/(π·d·ν) on `grid`'s frequencies (row-major, the
/// FFT's order), computed once for every PSF of an atlas. Exactly symmetric, H[r][c] = H[c][r]
/// (|ν| from the two frequencies' magnitudes in a fixed order), so it multiplies a transposed
/// spectrum unchanged.
pub fn disk_transfer(grid: Grid, d_um: f64) -> Vec<f64> {
    let n = grid.n;
    let df = 1.0 / (n as f64 * grid.step_um);
    let freq = |k: usize| if k < n / 2 { k as f64 } else { n as f64 - k as f64 } * df;
    (0..n * n)
        .map(|i| {
            let (a, b) = (freq(i / n), freq(i % n));
            let a = std::f64::consts::PI * d_um * a.max(b).hypot(a.min(b));
            if a < 1e-8 {
                1.0
            } else {
                2.0 * libm::j1(a) / a
            }
        })
        .collect()
}

/// [`convolve_disk`] of one PSF, or of two at once, with the transfer function `h` of
/// [`disk_transfer`]. Two real PSFs a, b ride one complex transform, z = a + i·b: H is real
/// and even, so IFFT(FFT(z)·H) = a ⊛ h + i·(b ⊛ h) and its real and imaginary parts are the two
/// convolutions. The inverse is the forward transform of the conjugate, IFFT(X) =
/// conj(FFT(conj X))/n², and the spectrum is never turned back: the forward pass leaves it
/// transposed, H (symmetric) multiplies it in that order, and the forward transform of a
/// transposed array, left transposed, is the transform in row-major order.
pub fn convolve_disk_pair(
    a: &[f64],
    b: Option<&[f64]>,
    grid: Grid,
    h: &[f64],
) -> (Vec<f64>, Option<Vec<f64>>) {
    use rustfft::num_complex::Complex64;
    let n = grid.n;
    let mut z: Vec<Complex64> = match b {
        Some(b) => a
            .iter()
            .zip(b)
            .map(|(&x, &y)| Complex64::new(x, y))
            .collect(),
        None => a.iter().map(|&x| Complex64::new(x, 0.0)).collect(),
    };
    let mut t = psf::fft2_within_transposed(&mut z, n, 0..n);
    for (v, h) in t.iter_mut().zip(h) {
        *v = (*v * h).conj();
    }
    // FFT(conj(X)) = n²·conj(IFFT(X)): the real part is n²·(a ⊛ h), the imaginary −n²·(b ⊛ h).
    let u = psf::fft2_within_transposed(&mut t, n, 0..n);
    let nn = (n * n) as f64;
    let ca = u.iter().map(|v| v.re / nn).collect();
    let cb = b.map(|_| u.iter().map(|v| -v.im / nn).collect());
    (ca, cb)
}
