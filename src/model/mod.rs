//! The CPU reference model in f64: the specification that the GPU passes implement.
//! Each module is the twin of one shader: `star` ↔ `shaders/star.wgsl`,
//! `detector` ↔ `shaders/detector.wgsl`, `rng` ↔ `shaders/common/rng.wgsl`, `sensor` ↔ `shaders/sensor.wgsl`.

pub mod detector;
pub mod rng;
pub mod sensor;
pub mod star;
