//! OpenEXR output (the `exr` crate): one f32 channel `Y` of noiseless expected electrons.

use std::path::Path;

use exr::prelude::*;

use crate::centroid::image::MAX_PIXELS;
use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;
use crate::io::frame_data::{check_declared, check_size, FrameData, ReadFrame};

/// Writes a `width` × `height` f32 image to `path` as single-channel EXR, atomically.
pub fn write_exr(path: &Path, width: u32, height: u32, values: &[f32]) -> Result<()> {
    write_atomic(path, |tmp| {
        let channel = AnyChannel::new("Y", FlatSamples::F32(values.to_vec()));
        let layer = Layer::new(
            (width as usize, height as usize),
            LayerAttributes::named("expected_e"),
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(vec![channel].into()),
        );
        Image::from_layer(layer)
            .write()
            .to_file(tmp)
            .map_err(|e| Error::Format {
                path: path.to_owned(),
                message: e.to_string(),
            })
    })
}

/// An EXR frame for the centroider ([`read_exr`]'s `Y` channel as f32, its size checked).
pub fn read_exr_frame(path: &Path) -> Result<ReadFrame> {
    let (w, h, v) = read_exr(path)?;
    check_size(path, w as usize, h as usize)?;
    Ok(ReadFrame {
        width: w as usize,
        height: h as usize,
        data: FrameData::F32(v),
        gain_e_per_adu: None,
        saturate_adu: None,
    })
}

/// Reads the `Y` channel of an EXR written by [`write_exr`]: (width, height, values).
pub fn read_exr(path: &Path) -> Result<(u32, u32, Vec<f32>)> {
    let err = |m: String| Error::Format {
        path: path.to_owned(),
        message: m,
    };
    // The header first: the exr crate allocates what a header's data window declares (a fuzzed
    // 1.7 kB file asked for 34 GB), so every layer's size is checked before pixels are read.
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| err(e.to_string()))?;
    for h in meta.headers.iter() {
        let (w, hh) = (h.layer_size.0, h.layer_size.1);
        let samples = w
            .checked_mul(hh)
            .and_then(|n| n.checked_mul(h.channels.list.len().max(1)));
        if samples.is_none_or(|n| n > MAX_PIXELS) {
            return Err(err(format!(
                "a layer of {w} x {hh} px and {} channel(s) exceeds the limit of {} samples",
                h.channels.list.len(),
                MAX_PIXELS
            )));
        }
        // Decoded as f32: 4 bytes a sample.
        check_declared(path, w, hh, h.channels.list.len(), 4)?;
    }
    let image = read_first_flat_layer_from_file(path).map_err(|e| err(e.to_string()))?;
    let layer = image.layer_data;
    let size = layer.size;
    let ch = layer
        .channel_data
        .list
        .iter()
        .find(|c| c.name.eq("Y"))
        .ok_or_else(|| err("no Y channel".into()))?;
    let values = ch.sample_data.values_as_f32().collect();
    Ok((size.0 as u32, size.1 as u32, values))
}
