//! The sky side of the rig: the Hipparcos catalogue ([`catalog`]), the pointing and the
//! gnomonic projection ([`pointing`]), field queries ([`field_query`]), the star plate
//! ([`plate`]), stellar photometry ([`photometry`]), the rig's LED → sphere → band-pass → ND
//! source chain ([`source_chain`]), and a `sky` scene's stars through all of them ([`starfield`]). CPU
//! only, f64. (The Wahba solvers are [`crate::attitude`]; the scene of any kind is
//! [`crate::scene`].)

pub mod catalog;
pub mod field_query;
pub mod photometry;
pub mod plate;
pub mod pointing;
pub mod source_chain;
pub mod starfield;
