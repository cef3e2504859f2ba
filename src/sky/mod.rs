//! The sky side of the rig: the Hipparcos catalogue ([`catalog`]), attitudes and the gnomonic
//! projection ([`attitude`]), field queries ([`field`]), the star plate ([`plate`]), stellar
//! photometry ([`photometry`]) and the rig's LED → sphere → band-pass → ND source chain
//! ([`rig`]). CPU only, f64.

pub mod attitude;
pub mod catalog;
pub mod field;
pub mod photometry;
pub mod plate;
pub mod rig;
pub mod scene;
