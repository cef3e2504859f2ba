//! NumPy `.npy` frames (the `npyz` crate; NEP 1's format, version 1.0): the u16 ADU image as a
//! C-order (height, width) array of little-endian `<u2`, so `numpy.load` gives `a[row, column]`
//! in the truth's pixel convention. The reader takes any 2-D `<u2` or float array back.

use std::io::{BufWriter, Write};
use std::path::Path;

use npyz::WriterBuilder;

use crate::error::{Error, Result};
use crate::io::atomic::write_atomic;
use crate::io::frame_data::{check_declared, check_size, FrameData, ReadFrame};

/// Writes a `width` × `height` u16 image to `path` as `.npy`, atomically.
pub fn write_npy(path: &Path, width: u32, height: u32, adu: &[u16]) -> Result<()> {
    let fmt = |m: String| Error::Format {
        path: path.to_owned(),
        message: m,
    };
    if adu.len() as u64 != u64::from(width) * u64::from(height) {
        return Err(fmt("image size mismatch".into()));
    }
    write_atomic(path, |tmp| {
        let file = std::fs::File::create(tmp).map_err(|source| Error::Io {
            path: tmp.to_owned(),
            source,
        })?;
        let mut out = BufWriter::new(file);
        let mut w = npyz::WriteOptions::new()
            .dtype(npyz::DType::Plain(
                "<u2".parse().expect("a valid type string"),
            ))
            .shape(&[u64::from(height), u64::from(width)])
            .writer(&mut out)
            .begin_nd()
            .map_err(|e| fmt(e.to_string()))?;
        w.extend(adu.iter().copied())
            .map_err(|e| fmt(e.to_string()))?;
        w.finish().map_err(|e| fmt(e.to_string()))?;
        out.flush().map_err(|source| Error::Io {
            path: tmp.to_owned(),
            source,
        })
    })
}

/// A `.npy` frame for the centroider ([`read_npy`], its size checked).
pub fn read_npy_frame(path: &Path) -> Result<ReadFrame> {
    let (width, height, data) = read_npy(path)?;
    check_size(path, width, height)?;
    Ok(ReadFrame {
        width,
        height,
        data,
        gain_e_per_adu: None,
        saturate_adu: None,
    })
}

/// Reads a 2-D `.npy` array (C or Fortran order): (width, height, data as u16 when its type is
/// `<u2`, else f32).
pub fn read_npy(path: &Path) -> Result<(usize, usize, FrameData)> {
    let fmt = |m: String| Error::Format {
        path: path.to_owned(),
        message: m,
    };
    let file = std::fs::File::open(path).map_err(|source| Error::Io {
        path: path.to_owned(),
        source,
    })?;
    let npy = npyz::NpyFile::new(std::io::BufReader::new(file)).map_err(|e| fmt(e.to_string()))?;
    let shape = npy.shape().to_vec();
    let [h, w] = shape[..] else {
        return Err(fmt(format!(
            "a {}-D array {shape:?}; a 2-D frame is needed",
            shape.len()
        )));
    };
    let (w, h) = (w as usize, h as usize);
    let fortran = npy.order() == npyz::Order::Fortran;
    let type_str = match npy.dtype() {
        npyz::DType::Plain(t) => t.to_string(),
        other => return Err(fmt(format!("unsupported dtype {other:?}"))),
    };
    // Refused from the header, before any pixel is read: the pixel cap, then the bytes
    // the decoded values take (f64 read as such before narrowing).
    check_size(path, w, h)?;
    let bytes = if type_str == "<f8" { 8 } else { 4 };
    check_declared(path, w, h, 1, bytes)?;
    let err = |e: std::io::Error| fmt(e.to_string());
    let transpose = |v: Vec<f32>| -> Vec<f32> {
        if v.len() != w * h {
            return v; // refused below by the length check
        }
        let mut t = vec![0.0; v.len()];
        for c in 0..w {
            for r in 0..h {
                t[r * w + c] = v[c * h + r];
            }
        }
        t
    };
    let data = if type_str == "<u2" && !fortran {
        FrameData::U16(npy.into_vec::<u16>().map_err(err)?)
    } else {
        let v: Vec<f32> = match type_str.as_str() {
            "<u2" => npy
                .into_vec::<u16>()
                .map_err(err)?
                .into_iter()
                .map(f32::from)
                .collect(),
            "<f4" => npy.into_vec::<f32>().map_err(err)?,
            "<f8" => npy
                .into_vec::<f64>()
                .map_err(err)?
                .into_iter()
                .map(|x| x as f32)
                .collect(),
            other => return Err(fmt(format!("unsupported dtype `{other}` (<u2, <f4, <f8)"))),
        };
        if fortran {
            // Column-major data: transpose to rows; u16 comes back as f32 then.
            FrameData::F32(transpose(v))
        } else {
            FrameData::F32(v)
        }
    };
    let n = match &data {
        FrameData::U16(v) => v.len(),
        FrameData::F32(v) => v.len(),
    };
    if n != w * h {
        return Err(fmt(format!("{n} values for a {w} x {h} array")));
    }
    Ok((w, h, data))
}
