//! A batch job's plan: each frame's parameters, drawn from (job seed, frame index) alone, and
//! the configuration of each frame (the job's with those parameters in), validated before any
//! frame is rendered. It is configuration, so it lives here; `batch` runs the plan.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::rng::{draw, uniform_open01, Counter, Purpose};

use super::{AttitudeMode, Config, SceneKind};

/// One frame's parameters (what the manifest records).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameParams {
    /// Frame index.
    pub frame: u32,
    /// Exposure, s.
    pub exposure_s: f64,
    /// Detector temperature, °C.
    pub temperature_c: f64,
    /// Boresight right ascension, deg.
    pub ra_deg: f64,
    /// Boresight declination, deg.
    pub dec_deg: f64,
    /// Roll, deg.
    pub roll_deg: f64,
    /// Faintest magnitude of a `random` scene.
    pub mag_max: f64,
    /// Star seed of a `random` scene.
    pub scene_seed: u64,
}

/// Frame `k`'s parameters under the job `cfg` (before validation).
pub fn frame_params(cfg: &Config, k: u32) -> FrameParams {
    let b = &cfg.batch;
    let w = draw(b.seed, Counter::new(Purpose::Batch, k));
    let a = draw(b.seed, Counter::new(Purpose::Batch, k).with_draw(1));
    let range = |r: Option<[f64; 2]>, u: u32, base: f64| {
        r.map_or(base, |[lo, hi]| lo + (hi - lo) * uniform_open01(u))
    };
    let (ra, dec, roll) = match b.attitude {
        AttitudeMode::Fixed => (
            cfg.pointing.ra_deg,
            cfg.pointing.dec_deg,
            cfg.pointing.roll_deg,
        ),
        AttitudeMode::Random => (
            360.0 * uniform_open01(a[0]),
            (2.0 * uniform_open01(a[1]) - 1.0).asin().to_degrees(),
            360.0 * uniform_open01(a[2]),
        ),
    };
    let mut p = FrameParams {
        frame: k,
        exposure_s: range(b.exposure_s, w[0], cfg.detector.exposure_s),
        temperature_c: range(b.temperature_c, w[1], cfg.detector.temperature_c),
        ra_deg: ra,
        dec_deg: dec,
        roll_deg: roll,
        mag_max: range(b.mag_max, w[2], cfg.scene.mag_max),
        scene_seed: if cfg.scene.kind == SceneKind::Random {
            u64::from(w[3]) << 32 | u64::from(a[3])
        } else {
            cfg.scene.seed
        },
    };
    for o in b.overrides.iter().filter(|o| o.frame == k) {
        p.exposure_s = o.exposure_s.unwrap_or(p.exposure_s);
        p.temperature_c = o.temperature_c.unwrap_or(p.temperature_c);
        p.ra_deg = o.ra_deg.unwrap_or(p.ra_deg);
        p.dec_deg = o.dec_deg.unwrap_or(p.dec_deg);
        p.roll_deg = o.roll_deg.unwrap_or(p.roll_deg);
    }
    p
}

/// The configuration of one frame: the job's with the frame's parameters in.
pub fn frame_config(cfg: &Config, p: &FrameParams) -> Config {
    let mut c = cfg.clone();
    c.detector.exposure_s = p.exposure_s;
    c.detector.temperature_c = p.temperature_c;
    c.pointing.ra_deg = p.ra_deg;
    c.pointing.dec_deg = p.dec_deg;
    c.pointing.roll_deg = p.roll_deg;
    if cfg.batch.attitude == AttitudeMode::Random {
        c.pointing.quaternion = None;
    }
    c.scene.mag_max = p.mag_max;
    c.scene.seed = p.scene_seed;
    c.render.frames = 1;
    c
}

/// Every frame's parameters, each frame's configuration validated first: an error names the
/// frame and the key, and nothing has been rendered.
pub fn plan(cfg: &Config) -> Result<Vec<FrameParams>> {
    cfg.validate()?;
    let b = &cfg.batch;
    if b.frames == 0 || b.views.is_empty() {
        return Err(Error::Invalid {
            key: "batch".into(),
            message: "needs at least one frame and one view".into(),
        });
    }
    for (i, o) in b.overrides.iter().enumerate() {
        if o.frame >= b.frames {
            return Err(Error::Invalid {
                key: format!("batch.overrides[{i}].frame"),
                message: format!(
                    "{} is not a frame of this job (0…{})",
                    o.frame,
                    b.frames - 1
                ),
            });
        }
    }
    (0..b.frames)
        .map(|k| {
            let p = frame_params(cfg, k);
            frame_config(cfg, &p)
                .validate()
                .map_err(|e| Error::Invalid {
                    key: format!("batch frame {k}"),
                    message: e.to_string(),
                })?;
            Ok(p)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_parameters_depend_on_the_seed_and_index_only() {
        let mut cfg = Config::default();
        cfg.batch.exposure_s = Some([0.05, 0.2]);
        cfg.batch.temperature_c = Some([-25.0, 60.0]);
        cfg.batch.attitude = AttitudeMode::Random;
        let a = frame_params(&cfg, 7);
        assert_eq!(a, frame_params(&cfg, 7));
        assert_ne!(a, frame_params(&cfg, 8));
        assert!((0.05..=0.2).contains(&a.exposure_s) && (-25.0..=60.0).contains(&a.temperature_c));
        cfg.batch.frames = 1000;
        let decs: Vec<f64> = (0..1000).map(|k| frame_params(&cfg, k).dec_deg).collect();
        // Uniform over the sphere: half the pointings within 30° of the equator.
        let near = decs.iter().filter(|d| d.abs() < 30.0).count();
        assert!((450..550).contains(&near), "{near}");
        cfg.batch.seed = 2;
        assert_ne!(a, frame_params(&cfg, 7));
    }

    #[test]
    fn frame_parameters_survive_the_manifest_bit_for_bit() {
        // Resume compares a manifest's parameters with the plan's: JSON must round-trip f64
        // exactly (serde_json's `float_roundtrip`; without it ~1 value in 3 came back 1 ULP off).
        let mut cfg = Config::default();
        cfg.batch.exposure_s = Some([0.05, 0.2]);
        cfg.batch.temperature_c = Some([-25.0, 60.0]);
        cfg.batch.attitude = AttitudeMode::Random;
        for k in 0..500 {
            let p = frame_params(&cfg, k);
            let back: FrameParams =
                serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
            assert_eq!(back, p);
        }
    }
}
