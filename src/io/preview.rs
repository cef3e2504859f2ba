//! 8-bit previews for people: an asinh stretch of a frame, and a contact sheet of previews.
//!
//! The stretch (Lupton et al. 2004, PASP 116, 133, for the asinh idea): with b the frame's
//! median (the background) and h its 99.95th percentile, x = (adu − b)/(h − b) and the grey
//! level is 255·asinh(x/β)/asinh(1/β), clipped to [0, 255], β = 0.05: faint stars lift off the
//! background while bright cores stay unsaturated. Previews are not data; the FITS are.

use std::io::BufWriter;
use std::path::Path;

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;

/// The asinh softening of the stretch.
pub const ASINH_BETA: f64 = 0.05;

fn quantile(sorted: &[u16], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    f64::from(sorted[i])
}

/// The 8-bit asinh-stretched grey levels of a frame.
pub fn stretch(adu: &[u16]) -> Vec<u8> {
    // Quantiles from a strided sample (every 7th pixel: exact enough for a display stretch).
    let mut s: Vec<u16> = adu.iter().step_by(7).copied().collect();
    s.sort_unstable();
    let (b, h) = (quantile(&s, 0.5), quantile(&s, 0.9995));
    let span = (h - b).max(1.0);
    let norm = (1.0 / ASINH_BETA).asinh();
    adu.iter()
        .map(|&v| {
            let x = (f64::from(v) - b) / span;
            (255.0 * (x / ASINH_BETA).asinh() / norm)
                .clamp(0.0, 255.0)
                .round() as u8
        })
        .collect()
}

fn write_grey8(path: &Path, width: u32, height: u32, grey: Vec<u8>) -> Result<()> {
    write_atomic(path, |tmp| {
        let img = image::GrayImage::from_raw(width, height, grey).ok_or_else(|| Error::Format {
            path: path.to_owned(),
            message: "image size mismatch".into(),
        })?;
        let file = std::fs::File::create(tmp).map_err(|source| Error::Io {
            path: tmp.to_owned(),
            source,
        })?;
        img.write_to(&mut BufWriter::new(file), image::ImageFormat::Png)
            .map_err(|e| Error::Format {
                path: path.to_owned(),
                message: e.to_string(),
            })
    })
}

/// Writes the asinh preview of a frame as an 8-bit PNG, atomically.
pub fn write_preview(path: &Path, width: u32, height: u32, adu: &[u16]) -> Result<()> {
    write_grey8(path, width, height, stretch(adu))
}

/// Tiles the previews `files` (8-bit PNGs; missing ones are left black) into a sheet of
/// `columns` thumbnails `thumb_px` wide, in order, written atomically to `path`.
pub fn write_contact_sheet(
    path: &Path,
    files: &[std::path::PathBuf],
    columns: u32,
    thumb_px: u32,
) -> Result<()> {
    let n = files.len() as u32;
    let cols = columns.clamp(1, n.max(1));
    let rows = n.div_ceil(cols).max(1);
    let mut sheet = image::GrayImage::new(cols * thumb_px, rows * thumb_px);
    for (i, f) in files.iter().enumerate() {
        let Ok(img) = image::open(f) else { continue };
        let t = img
            .resize(thumb_px, thumb_px, image::imageops::FilterType::Triangle)
            .to_luma8();
        let (x0, y0) = ((i as u32 % cols) * thumb_px, (i as u32 / cols) * thumb_px);
        image::imageops::overlay(&mut sheet, &t, i64::from(x0), i64::from(y0));
    }
    let (w, h) = sheet.dimensions();
    write_grey8(path, w, h, sheet.into_raw())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stretch_puts_the_background_at_black_and_keeps_cores_below_white() {
        let mut adu = vec![100u16; 10_000];
        adu[5000] = 60_000;
        for v in adu.iter_mut().skip(17).step_by(97) {
            *v = 400; // faint stars, ~1 % of the pixels
        }
        let g = stretch(&adu);
        assert_eq!(g[0], 0, "background is black");
        assert!(g[17] > 100, "faint stars lift off: {}", g[17]);
        assert_eq!(g[5000], 255, "the brightest core clips at white");
        // Monotone.
        let mut v: Vec<(u16, u8)> = adu.iter().copied().zip(g.iter().copied()).collect();
        v.sort();
        assert!(v.windows(2).all(|w| w[0].1 <= w[1].1));
    }
}
