//! The CPU reference model in f64: the specification that the GPU passes implement.
//! Each module is the twin of one shader: `star` ↔ `shaders/star.wgsl`,
//! `detector` ↔ `shaders/detector.wgsl`, `rng` ↔ `shaders/common/rng.wgsl`,
//! `sensor` ↔ `shaders/sensor.wgsl`. `poisson` holds the samplers the detector and sensor
//! twins share, `defects` the sensor's settings. `motion` has no shader: it turns a moving star
//! into sub-stars on the host. (`shaders/star_atlas.wgsl`'s twin is `optics::atlas`.)

pub mod defects;
pub mod detector;
pub mod motion;
pub mod poisson;
pub mod rng;
pub mod sensor;
pub mod star;
