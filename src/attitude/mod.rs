//! Attitude from star images: centroids → sensor-frame unit vectors ([`vectors`]) → matched
//! catalogue vectors → Wahba's problem ([`wahba`]). CPU, f64.

pub mod vectors;
pub mod wahba;
