//! The centroider on arbitrary frames: two bytes give the size (1–64 px a side), the rest the
//! 16-bit pixels (repeated to fill the frame). Any result, never a panic or a hang.
#![no_main]

use libfuzzer_sys::fuzz_target;
use starplate::centroid::image::Image;
use starplate::centroid::{centroid_frame, CentroidParams, Method};

fuzz_target!(|data: &[u8]| {
    if data.len() < 4 {
        return;
    }
    let (w, h) = (usize::from(data[0] % 64) + 1, usize::from(data[1] % 64) + 1);
    let body = &data[3..];
    let pixels: Vec<u16> = (0..w * h)
        .map(|i| {
            let k = (2 * i) % (body.len().max(2) - 1);
            u16::from_le_bytes([body[k % body.len()], body[(k + 1) % body.len()]])
        })
        .collect();
    let Ok(img) = Image::new(w, h, &pixels) else {
        return;
    };
    let method = [Method::Cog, Method::Iwc, Method::Gauss][usize::from(data[2] % 3)];
    let p = CentroidParams {
        method,
        ..Default::default()
    };
    if let Ok(r) = centroid_frame(&img, &p, None) {
        for s in &r.stars {
            assert!(s.x.is_finite() && s.y.is_finite(), "a non-finite centroid");
        }
    }
});
