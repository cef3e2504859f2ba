//! Benchmarks that are also products: their reports are what users compare tools by.

pub mod centroid;
