//! The rig's geometry: a star-plate position → the collimated beam's
//! direction → a star-sensor pixel, and back.
//!
//! **Collimator.** A pinhole at plate position (x, y) mm (plate axes: x right, y up, seen from
//! the sensor) on the focal plane of a collimator of focal length f_c leaves as a parallel beam.
//! The collimator's image height is f_c·tan θ plus its Brown–Conrady distortion D_c, so the
//! beam's tangents (a, b) solve (x, y)/f_c = D_c(a, b) (Newton, [`Distortion::undistort`],
//! to 1e-15 in normalised units). In the rig frame (X the collimator's axis, Y right, Z down:
//! DESIGN.md §4) the beam points along (1, a, −b)/‖·‖.
//!
//! **Star sensor.** A direction s in the sensor frame (X boresight, Y right, Z down) has the
//! tangents (t_y, t_z) = (s_Y, s_Z)/s_X. The detector is turned by ρ about the boresight
//! (`sensor.rotation_deg`, from +Y towards +Z): in its own axes the tangents are
//! u = cos ρ·t_y + sin ρ·t_z, v = −sin ρ·t_y + cos ρ·t_z. The lens distorts them by D_s
//! (`[sensor.distortion]`) and the pixel is the principal point plus f/p·D_s(u, v)
//! (`sensor.principal_offset_px` from the frame's centre ((W − 1)/2, (H − 1)/2)). The inverse
//! is the same chain backwards, with D_s inverted by Newton to 1e-15 (1e-11 px for f/p ≈ 1e4).
//!
//! Both distortions are checked to be one-to-one over the field they serve
//! ([`Distortion::check_over`]) when the configuration is validated, so the inverses exist.
//!
//! ```
//! use starplate::optics::geometry::RigGeometry;
//!
//! let cfg = starplate::config::Config::default_scene();
//! let geo = cfg.geometry();
//! // A pinhole 50 mm right of and 20 mm above the collimator's axis…
//! let ((x, y), beam) = geo.plate_to_pixel(50.0, 20.0)?.expect("in front of the sensor");
//! assert!(x > 1023.5 && y < 1023.5 && beam[0] > 0.99);
//! // …and back from its pixel, within a nanometre.
//! let (px, py) = geo.pixel_to_plate(x, y);
//! assert!((px - 50.0).abs() < 1e-6 && (py - 20.0).abs() < 1e-6);
//! # Ok::<(), starplate::error::Error>(())
//! ```

use crate::centroid::Centroid;
use crate::error::Result;
use crate::optics::distortion::Distortion;

/// The collimator's mapping between the star plate and the beam directions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Collimator {
    /// Focal length, mm.
    pub focal_length_mm: f64,
    /// Distortion of plate position against f·tan θ.
    pub distortion: Distortion,
}

impl Collimator {
    /// The beam's unit direction (rig frame) of the pinhole at plate (x, y) mm.
    pub fn direction_of_plate(&self, x_mm: f64, y_mm: f64) -> Result<[f64; 3]> {
        let f = self.focal_length_mm;
        let (a, b) =
            self.distortion
                .undistort(x_mm / f, y_mm / f, "optics.collimator.distortion")?;
        let n = (1.0 + a * a + b * b).sqrt();
        Ok([1.0 / n, a / n, -b / n])
    }

    /// The plate position, mm, whose beam has direction `s` (rig frame); `None` behind.
    pub fn plate_of_direction(&self, s: [f64; 3]) -> Option<(f64, f64)> {
        (s[0] > 1e-12).then(|| {
            let (xd, yd) = self.distortion.distort(s[1] / s[0], -s[2] / s[0]);
            (xd * self.focal_length_mm, yd * self.focal_length_mm)
        })
    }

    /// Where a plate maker who knows D_c puts the pinhole of a star whose ideal (undistorted)
    /// plate position is (x, y) mm: f·D_c(x/f, y/f), so that its beam leaves along the star.
    pub fn precompensate(&self, x_mm: f64, y_mm: f64) -> (f64, f64) {
        let f = self.focal_length_mm;
        let (xd, yd) = self.distortion.distort(x_mm / f, y_mm / f);
        (xd * f, yd * f)
    }
}

/// The star sensor's geometry: focal length over pixel pitch, principal point, the detector's
/// rotation about the boresight, and the lens's distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Focal length over pixel pitch, px.
    pub focal_px: f64,
    /// Principal point column, px (0-based).
    pub cx_px: f64,
    /// Principal point row, px.
    pub cy_px: f64,
    /// The detector's rotation about the boresight, rad (from +Y towards +Z).
    pub rotation_rad: f64,
    /// The lens's distortion (normalised coordinates in the detector's axes).
    pub distortion: Distortion,
}

impl Camera {
    /// A camera with its principal point on the centre of a `w` × `h` frame, no rotation and
    /// no distortion.
    pub fn centred(focal_length_mm: f64, pixel_pitch_um: f64, w: u32, h: u32) -> Self {
        Self {
            focal_px: focal_length_mm * 1000.0 / pixel_pitch_um,
            cx_px: 0.5 * (f64::from(w) - 1.0),
            cy_px: 0.5 * (f64::from(h) - 1.0),
            rotation_rad: 0.0,
            distortion: Distortion::default(),
        }
    }

    /// Whether the camera is the plain centred pinhole (no rotation, no distortion).
    pub fn is_ideal(&self) -> bool {
        self.rotation_rad == 0.0 && self.distortion.is_none()
    }

    /// The pixel position of a sensor-frame direction (distortion applied), `None` behind the
    /// sensor.
    pub fn project(&self, s: [f64; 3]) -> Option<(f64, f64)> {
        (s[0] > 1e-12).then(|| {
            let (ty, tz) = (s[1] / s[0], s[2] / s[0]);
            let (sr, cr) = self.rotation_rad.sin_cos();
            let (u, v) = (cr * ty + sr * tz, -sr * ty + cr * tz);
            let (ud, vd) = self.distortion.distort(u, v);
            (
                self.cx_px + self.focal_px * ud,
                self.cy_px + self.focal_px * vd,
            )
        })
    }

    /// The unit vector (sensor frame) of pixel position (x, y), distortion removed. A pixel
    /// where the lens folds over (refused for the frame by validation) keeps its distorted
    /// tangents.
    pub fn unit_vector(&self, x_px: f64, y_px: f64) -> [f64; 3] {
        let (u, v) = self.detector_tangents(x_px, y_px);
        let (sr, cr) = self.rotation_rad.sin_cos();
        let (ty, tz) = (cr * u - sr * v, sr * u + cr * v);
        let n = (1.0 + ty * ty + tz * tz).sqrt();
        [1.0 / n, ty / n, tz / n]
    }

    /// The field tangents (u, v) of pixel position (x, y) in the detector's axes, distortion
    /// removed (not yet turned back by the rotation): the first step of [`Self::unit_vector`].
    pub fn detector_tangents(&self, x_px: f64, y_px: f64) -> (f64, f64) {
        let (ud, vd) = (
            (x_px - self.cx_px) / self.focal_px,
            (y_px - self.cy_px) / self.focal_px,
        );
        self.distortion
            .undistort(ud, vd, "sensor.distortion")
            .unwrap_or((ud, vd))
    }

    /// The half-widths (normalised distorted coordinates, detector axes) of a `w` × `h` frame,
    /// with a 5 % margin: the box whose every point needs an inverse.
    pub fn frame_half_tangents(&self, w: u32, h: u32) -> (f64, f64) {
        let hx = (self.cx_px + 0.5).max(f64::from(w) - 0.5 - self.cx_px);
        let hy = (self.cy_px + 0.5).max(f64::from(h) - 0.5 - self.cy_px);
        (1.05 * hx / self.focal_px, 1.05 * hy / self.focal_px)
    }

    /// A centroid's angular 1σ, rad (its x and y σ averaged; a floor of 1e-3 px keeps
    /// noiseless fits finite).
    pub fn sigma_rad(&self, c: &Centroid) -> f64 {
        let s = 0.5 * (c.sigma_x_px + c.sigma_y_px);
        let s = if s.is_finite() { s.max(1e-3) } else { 1.0 };
        s / self.focal_px
    }
}

/// A pixel position (column, row) and the beam's unit direction that lands there.
pub type PixelAndBeam = ((f64, f64), [f64; 3]);

/// The whole chain of a configuration: plate → beam → pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigGeometry {
    /// The collimator.
    pub collimator: Collimator,
    /// The star sensor.
    pub camera: Camera,
}

impl RigGeometry {
    /// Plate (x, y) mm → pixel, with the beam's direction; `None` for a beam that misses the
    /// sensor's front (a pinhole absurdly far off the axis). The sensor is aligned with the
    /// rig here; the views turn directions by their rotations afterwards.
    pub fn plate_to_pixel(&self, x_mm: f64, y_mm: f64) -> Result<Option<PixelAndBeam>> {
        let s = self.collimator.direction_of_plate(x_mm, y_mm)?;
        Ok(self.camera.project(s).map(|p| (p, s)))
    }

    /// Pixel → plate (x, y) mm: the inverse of [`Self::plate_to_pixel`].
    pub fn pixel_to_plate(&self, x_px: f64, y_px: f64) -> (f64, f64) {
        self.collimator
            .plate_of_direction(self.camera.unit_vector(x_px, y_px))
            .expect("a pixel's direction is in front of the sensor")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strong() -> RigGeometry {
        RigGeometry {
            collimator: Collimator {
                focal_length_mm: 1122.5,
                distortion: Distortion {
                    k1: -0.005,
                    k2: 0.002,
                    p1: 1e-5,
                    ..Default::default()
                },
            },
            camera: Camera {
                rotation_rad: 0.3,
                cx_px: 1030.2,
                cy_px: 1017.9,
                distortion: Distortion {
                    k1: -0.04,
                    k2: 0.01,
                    k3: -0.002,
                    p1: 2e-4,
                    p2: -1e-4,
                },
                ..Camera::centred(53.6, 5.5, 2048, 2048)
            },
        }
    }

    /// Plate → pixel → plate and pixel → plate → pixel over the whole 12° field: 1e-9 px
    /// (Newton stops at 1e-15 normalised, 1e-11 px; 1e-9 leaves room for rounding in the
    /// rotation and the two mappings).
    #[test]
    fn plate_and_pixel_round_trips() {
        let g = strong();
        let mut worst: f64 = 0.0;
        for i in 0..=20 {
            for j in 0..=20 {
                let (x, y) = (-117.0 + 11.7 * i as f64, -117.0 + 11.7 * j as f64);
                let ((px, py), _) = g.plate_to_pixel(x, y).unwrap().unwrap();
                let (bx, by) = g.pixel_to_plate(px, py);
                // 1 px is 5.5 µm / 53.6 mm · 1122.5 mm = 0.115 mm on the plate.
                worst = worst.max((bx - x).hypot(by - y) / 0.115);
                let (qx, qy) = (20.0 + 100.0 * i as f64, 20.0 + 100.0 * j as f64);
                let (mx, my) = g.pixel_to_plate(qx, qy);
                let ((rx, ry), _) = g.plate_to_pixel(mx, my).unwrap().unwrap();
                worst = worst.max((rx - qx).hypot(ry - qy));
            }
        }
        assert!(worst < 1e-9, "worst {worst} px");
    }

    /// Conventions: with no distortion a pinhole at +x on the plate lands right of the centre
    /// (+column), at +y above it (−row); a detector turned by +90° sees +Y along its rows.
    #[test]
    fn conventions_of_the_axes_and_the_rotation() {
        let mut g = RigGeometry {
            collimator: Collimator {
                focal_length_mm: 1000.0,
                distortion: Distortion::default(),
            },
            camera: Camera::centred(50.0, 5.0, 101, 101),
        };
        // 1 mm on the plate: 1e-3 rad, 10 px at f/p = 10,000 px.
        let ((x, y), _) = g.plate_to_pixel(1.0, 0.0).unwrap().unwrap();
        assert!(
            (x - 60.0).abs() < 1e-9 && (y - 50.0).abs() < 1e-12,
            "{x} {y}"
        );
        let ((x, y), _) = g.plate_to_pixel(0.0, 1.0).unwrap().unwrap();
        assert!(
            (x - 50.0).abs() < 1e-12 && (y - 40.0).abs() < 1e-9,
            "{x} {y}"
        );
        g.camera.rotation_rad = std::f64::consts::FRAC_PI_2;
        let ((x, y), _) = g.plate_to_pixel(1.0, 0.0).unwrap().unwrap();
        assert!(
            (x - 50.0).abs() < 1e-9 && (y - 40.0).abs() < 1e-9,
            "{x} {y}"
        );
        // Self-test: the comparison sees a sign error in the rotation.
        g.camera.rotation_rad = -std::f64::consts::FRAC_PI_2;
        let ((_, y), _) = g.plate_to_pixel(1.0, 0.0).unwrap().unwrap();
        assert!((y - 40.0).abs() > 1.0);
    }

    /// The collimator's barrel distortion (k1 < 0) sends a pinhole's beam further out than
    /// f·tan θ: at the 8.5° corner by the report's −18.7 µm over the plate scale; a
    /// precompensated pinhole's beam leaves along the star.
    #[test]
    fn collimator_distortion_moves_beams_by_its_reported_amount() {
        let c = Collimator {
            focal_length_mm: 1122.5,
            distortion: Distortion {
                k1: -0.005,
                ..Default::default()
            },
        };
        let t = 8.5f64.to_radians().tan();
        let y_ideal = 1122.5 * t;
        let s = c.direction_of_plate(0.0, y_ideal).unwrap();
        let b = -s[2] / s[0];
        // The beam whose image height would be y_ideal + Δ, with Δ = −18.7 µm, is at tan θ:
        // moving the pinhole out by −Δ reaches it: tan θ − t ≈ −Δ/f.
        let delta_um = c.distortion.radial_um(8.5, 1122.5);
        assert!((delta_um + 18.7).abs() < 0.05, "{delta_um}");
        let want = t - delta_um * 1e-3 / 1122.5;
        assert!((b - want).abs() < 1e-8, "{b} vs {want}");
        let (x, y) = c.precompensate(0.0, y_ideal);
        let s = c.direction_of_plate(x, y).unwrap();
        assert!((-s[2] / s[0] - t).abs() < 1e-14);
    }
}
