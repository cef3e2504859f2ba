//! Attitude: the rotation from ICRS to the sensor frame, and the gnomonic projection.
//!
//! Sensor frame S (DESIGN.md §4 rig axes): +X is the boresight, +Y the image's right (detector
//! +x, columns), +Z the image's down (detector +y, rows); right-handed. A star's direction s
//! (in S) lands at tangent-plane coordinates (s_Y/s_X, s_Z/s_X). Pointing (α₀, δ₀, roll φ):
//! X = (cos δ₀ cos α₀, cos δ₀ sin α₀, sin δ₀); with φ = 0 the image's up is celestial north and
//! its right is west (the sky seen from inside, unmirrored); φ turns the image's up from north
//! through east. The quaternion q (scalar first, Hamilton) rotates ICRS vector components into
//! S components: v_S = q ⊗ v_ICRS ⊗ q*, named `q_sensor_from_icrs`.

use glam::{DMat3, DQuat, DVec3};

/// An attitude.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attitude {
    /// Rows: the sensor axes X, Y, Z in ICRS.
    c_sensor_from_icrs: DMat3,
}

impl Attitude {
    /// From the boresight's right ascension and declination and the roll, rad.
    pub fn from_ra_dec_roll(ra_rad: f64, dec_rad: f64, roll_rad: f64) -> Self {
        let (sa, ca) = ra_rad.sin_cos();
        let (sd, cd) = dec_rad.sin_cos();
        let (sr, cr) = roll_rad.sin_cos();
        let x = DVec3::new(cd * ca, cd * sa, sd);
        let north = DVec3::new(-sd * ca, -sd * sa, cd);
        let east = DVec3::new(-sa, ca, 0.0);
        let up = north * cr + east * sr;
        let right = -east * cr + north * sr;
        Self {
            c_sensor_from_icrs: DMat3::from_cols(x, right, -up).transpose(),
        }
    }

    /// From `q_sensor_from_icrs`, scalar first [q0, q1, q2, q3] (normalised here).
    pub fn from_quaternion(q: [f64; 4]) -> Self {
        Self {
            c_sensor_from_icrs: DMat3::from_quat(quat_scalar_first(q).normalize()),
        }
    }

    /// `q_sensor_from_icrs` as a glam quaternion.
    pub fn rotation(&self) -> DQuat {
        quat_scalar_first(self.quaternion())
    }

    /// Angle of the rotation from `self` to `other`, rad (atan2 of the relative quaternion's
    /// parts: exact near zero, where acos of a dot product loses half the digits).
    pub fn angle_to(&self, other: &Attitude) -> f64 {
        let d = self.rotation().inverse() * other.rotation();
        2.0 * d.xyz().length().atan2(d.w.abs())
    }

    /// `q_sensor_from_icrs`, scalar first, with q0 ≥ 0.
    pub fn quaternion(&self) -> [f64; 4] {
        let q = DQuat::from_mat3(&self.c_sensor_from_icrs);
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        [s * q.w, s * q.x, s * q.y, s * q.z]
    }

    /// Boresight (α, δ) and roll, rad.
    pub fn ra_dec_roll(&self) -> (f64, f64, f64) {
        let m = self.c_sensor_from_icrs.transpose();
        let (x, right) = (m.x_axis, m.y_axis);
        let ra = x.y.atan2(x.x).rem_euclid(std::f64::consts::TAU);
        let dec = x.z.clamp(-1.0, 1.0).asin();
        let (sa, ca) = ra.sin_cos();
        let (sd, cd) = dec.sin_cos();
        let north = DVec3::new(-sd * ca, -sd * sa, cd);
        let east = DVec3::new(-sa, ca, 0.0);
        // right = −east·cos φ + north·sin φ.
        let roll = right.dot(north).atan2(-right.dot(east));
        (ra, dec, roll)
    }

    /// An ICRS unit vector in the sensor frame.
    pub fn to_sensor(&self, u: [f64; 3]) -> [f64; 3] {
        let v = self.c_sensor_from_icrs * DVec3::from_array(u);
        v.to_array()
    }

    /// Tangent-plane coordinates (s_Y/s_X, s_Z/s_X) of an ICRS unit vector, `None` behind
    /// the sensor.
    pub fn project(&self, u: [f64; 3]) -> Option<(f64, f64)> {
        let s = self.to_sensor(u);
        (s[0] > 1e-12).then(|| (s[1] / s[0], s[2] / s[0]))
    }

    /// The ICRS unit vector of tangent-plane coordinates (t_y, t_z).
    pub fn unproject(&self, t_y: f64, t_z: f64) -> [f64; 3] {
        let s = DVec3::new(1.0, t_y, t_z).normalize();
        (self.c_sensor_from_icrs.transpose() * s).to_array()
    }
}

/// A scalar-first [q0, q1, q2, q3] quaternion as glam's (which stores x, y, z, w).
pub fn quat_scalar_first(q: [f64; 4]) -> DQuat {
    DQuat::from_xyzw(q[1], q[2], q[3], q[0])
}

/// Unit vector of (α, δ), rad.
pub fn unit_vector(ra_rad: f64, dec_rad: f64) -> [f64; 3] {
    let (sa, ca) = ra_rad.sin_cos();
    let (sd, cd) = dec_rad.sin_cos();
    [cd * ca, cd * sa, sd]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roll_zero_puts_north_up_and_east_left() {
        let a = Attitude::from_ra_dec_roll(1.0, 0.3, 0.0);
        let n = a.project(unit_vector(1.0, 0.31)).unwrap();
        let e = a.project(unit_vector(1.01, 0.3)).unwrap();
        assert!(n.1 < 0.0 && n.0.abs() < 1e-12, "north is up (−Z): {n:?}");
        assert!(e.0 < 0.0, "east is left (−Y): {e:?}");
    }

    #[test]
    fn projection_and_attitude_round_trip() {
        let a = Attitude::from_ra_dec_roll(4.0, -0.7, 0.4);
        for (ty, tz) in [(0.0, 0.0), (0.1, -0.05), (-0.1, 0.1)] {
            let (ry, rz) = a.project(a.unproject(ty, tz)).unwrap();
            assert!((ry - ty).abs() < 1e-14 && (rz - tz).abs() < 1e-14);
        }
        let (ra, dec, roll) = a.ra_dec_roll();
        assert!(
            (ra - 4.0).abs() < 1e-12 && (dec + 0.7).abs() < 1e-12 && (roll - 0.4).abs() < 1e-12
        );
        let b = Attitude::from_quaternion(a.quaternion());
        let u = unit_vector(4.05, -0.68);
        let (p, q) = (a.to_sensor(u), b.to_sensor(u));
        assert!((0..3).all(|i| (p[i] - q[i]).abs() < 1e-14), "{p:?} {q:?}");
        // Scalar first: the identity attitude is [1, 0, 0, 0] (boresight at RA 0, Dec 0 with
        // the right axis to −east, is not the identity; the quaternion of the identity matrix is).
        let id = Attitude::from_quaternion([1.0, 0.0, 0.0, 0.0]);
        assert_eq!(id.to_sensor([0.0, 1.0, 0.0]), [0.0, 1.0, 0.0]);
    }
}
