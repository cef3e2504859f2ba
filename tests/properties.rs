//! Property tests (proptest): geometry round trips (sky ↔ tangent plane ↔ plate ↔ detector,
//! distortion and its inverse), rotation algebra, the Wahba solvers and Philox stream
//! independence, and the batch's shard partition. Each property states the tolerance it holds to and why.

use proptest::prelude::*;
use starplate::attitude::vectors::Camera;
use starplate::attitude::wahba::{q_method, svd, Observation};
use starplate::decouple::{angles, rotation};
use starplate::model::rng::{draw, uniform_open01, Counter, Purpose};
use starplate::sky::pointing::Attitude;

/// `key` from the environment, else `default`.
fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

fn attitude() -> impl Strategy<Value = Attitude> {
    (0.0..std::f64::consts::TAU, -1.5..1.5f64, -3.2..3.2f64)
        .prop_map(|(ra, dec, roll)| Attitude::from_ra_dec_roll(ra, dec, roll))
}

fn angle_between(a: &Attitude, b: &Attitude) -> f64 {
    a.angle_to(b)
}

proptest! {
    // A fixed seed: CI runs the same 256 cases every time (PROPTEST_RNG_SEED and PROPTEST_CASES
    // explore others).
    #![proptest_config(ProptestConfig {
        cases: env_or("PROPTEST_CASES", 256),
        rng_seed: proptest::test_runner::RngSeed::Fixed(env_or("PROPTEST_RNG_SEED", 20261214)),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// Shards partition a batch: every frame in exactly one shard, for any job and shard count.
    #[test]
    fn shards_partition_any_batch(frames in 0u32..5000, count in 1u32..64) {
        let mut hits = vec![0u8; frames as usize];
        for index in 0..count {
            for k in (starplate::batch::Shard { index, count }).frames(frames) {
                hits[k as usize] += 1;
            }
        }
        prop_assert!(hits.iter().all(|&h| h == 1));
    }

    /// Sky → tangent plane → sky, inside a 12° field: 1e-14 (a few ulps of tan θ ≤ 0.105).
    #[test]
    fn tangent_plane_round_trip(att in attitude(), tx in -0.105..0.105f64, ty in -0.105..0.105f64) {
        let (rx, ry) = att.project(att.unproject(tx, ty)).unwrap();
        prop_assert!((rx - tx).abs() < 1e-14 && (ry - ty).abs() < 1e-14);
    }

    /// Plate mm → field angle → detector px → plate mm (the sky scene's mapping): 1e-9 mm.
    #[test]
    fn plate_detector_round_trip(x_mm in -117.0..117.0f64, y_mm in -117.0..117.0f64) {
        let (f_c, cam) = (1122.5, Camera::centred(53.6, 5.5, 2048, 2048));
        let dir = [1.0, x_mm / f_c, -y_mm / f_c];
        let (px, py) = cam.project(dir).unwrap();
        let u = cam.unit_vector(px, py);
        let (bx, by) = (f_c * u[1] / u[0], -f_c * u[2] / u[0]);
        prop_assert!((bx - x_mm).abs() < 1e-9 && (by - y_mm).abs() < 1e-9, "{bx} {by}");
    }

    /// Distortion and its inverse: 1e-9 px over the frame for |k₁| ≤ 0.1, |k₂| ≤ 0.05 (the
    /// fixed point contracts by ~3|k₁|r² ≤ 0.007 a step: 20 steps are far below 1e-9).
    #[test]
    fn distortion_round_trip(k1 in -0.1..0.1f64, k2 in -0.05..0.05f64, x in 0.0..2047.0f64, y in 0.0..2047.0f64) {
        let mut cam = Camera::centred(53.6, 5.5, 2048, 2048);
        cam.distortion.k1 = k1;
        cam.distortion.k2 = k2;
        let (px, py) = cam.project(cam.unit_vector(x, y)).unwrap();
        prop_assert!((px - x).abs() < 1e-9 && (py - y).abs() < 1e-9);
    }

    /// Attitude ↔ quaternion ↔ (RA, Dec, roll): the same rotation to 1e-12 rad.
    #[test]
    fn attitude_representations_agree(att in attitude()) {
        let q = Attitude::from_quaternion(att.quaternion());
        prop_assert!(angle_between(&att, &q) < 1e-12);
        let (ra, dec, roll) = att.ra_dec_roll();
        prop_assert!(angle_between(&att, &Attitude::from_ra_dec_roll(ra, dec, roll)) < 1e-12);
        let n: f64 = att.quaternion().iter().map(|v| v * v).sum();
        prop_assert!((n - 1.0).abs() < 1e-14 && att.quaternion()[0] >= 0.0);
    }

    /// Rotation vectors: angles(rotation(v)) = v, and a rotation composed with its inverse is
    /// the identity, for |v| < π: 1e-12 rad.
    #[test]
    fn rotation_algebra(a in -1.0..1.0f64, b in -1.0..1.0f64, c in -1.0..1.0f64) {
        let v = [a, b, c];
        let back = angles(rotation(v));
        prop_assert!((0..3).all(|i| (back[i] - v[i]).abs() < 1e-12), "{back:?}");
        let id = angles(rotation(v) * rotation(v).inverse());
        prop_assert!(id.iter().all(|x| x.abs() < 1e-12));
        let w = [b, c, a];
        let ab = rotation(v) * rotation(w);
        let inv = angles(ab.inverse() * rotation(v) * rotation(w));
        prop_assert!(inv.iter().all(|x| x.abs() < 1e-12));
    }

    /// Wahba: noiseless vectors over the sphere give the attitude (q-method and SVD) to 1e-12.
    #[test]
    fn wahba_recovers_noiseless_attitudes(att in attitude(), seed in 0u64..1000, n in 2usize..30) {
        let obs: Vec<Observation> = (0..n as u32)
            .map(|i| {
                let r = draw(seed, Counter { index: i, frame: 0, purpose: Purpose::Scene, draw: 90 });
                let icrs = starplate::sky::pointing::unit_vector(
                    uniform_open01(r[0]) * std::f64::consts::TAU,
                    (2.0 * uniform_open01(r[1]) - 1.0).asin(),
                );
                Observation { sensor: att.to_sensor(icrs), icrs, sigma_rad: 1e-5 }
            })
            .collect();
        let (a, b) = (q_method(&obs), svd(&obs));
        if let (Ok(a), Ok(b)) = (a, b) {
            // Rounding grows with the problem's conditioning: the worst axis's σ from the
            // covariance over the σ of a well-spread set (σ_rad/√n) is 1 for vectors spread
            // over the sphere and large for a nearly collinear pair.
            let worst = (0..3).map(|i| a.covariance[i][i]).fold(0.0, f64::max).sqrt();
            let cond = worst * (n as f64).sqrt() / 1e-5;
            // Nearly collinear sets (a random pair a few degrees apart) are ill-posed: the
            // property is about solvers on problems that determine the attitude.
            prop_assume!(cond < 50.0);
            let tol = 1e-13 * (1.0 + cond);
            prop_assert!(angle_between(&a.attitude, &att) < tol, "cond {cond}");
            // With two stars B has rank 2 and the SVD's third singular pair comes only from the
            // determinant fix: measured 2e-12–3e-11 rad there, so the SVD is held to 1e-12
            // from three stars on (the q-method holds it from two).
            if n >= 3 {
                prop_assert!(angle_between(&b.attitude, &att) < tol, "cond {cond}");
            }
        }
    }
}

/// Correlation of the first uniforms of streams `c` and `v(c)` over `n` counters.
fn correlation(n: u32, v: impl Fn(Counter) -> Counter) -> f64 {
    let (mut sx, mut sy, mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        let c = Counter {
            index: 2 * i,
            frame: 3,
            purpose: Purpose::PixelPair,
            draw: 0,
        };
        let x = uniform_open01(draw(7, c)[0]);
        let y = uniform_open01(draw(7, v(c))[0]);
        sx += x;
        sy += y;
        sxy += x * y;
        sxx += x * x;
        syy += y * y;
    }
    let nf = f64::from(n);
    let cov = sxy / nf - sx * sy / nf / nf;
    cov / ((sxx / nf - (sx / nf).powi(2)) * (syy / nf - (sy / nf).powi(2))).sqrt()
}

/// Philox streams that differ in one counter word are uncorrelated: |r| < 5/√n for 4,000
/// uniforms (5σ), for each word of the counter.
#[test]
fn philox_streams_are_uncorrelated() {
    let n = 4000;
    let variants: [fn(Counter) -> Counter; 4] = [
        |c| Counter {
            index: c.index + 1,
            ..c
        },
        |c| Counter {
            frame: c.frame + 1,
            ..c
        },
        |c| Counter {
            purpose: Purpose::Ptrs0,
            ..c
        },
        |c| Counter {
            draw: c.draw + 1,
            ..c
        },
    ];
    for (k, v) in variants.iter().enumerate() {
        let r = correlation(n, v);
        assert!(
            r.abs() < 5.0 / f64::from(n).sqrt(),
            "counter word {k}: r = {r}"
        );
    }
    // Self-test that must fail the bound: a stream against itself.
    assert!(correlation(n, |c| c) > 0.999);
}
