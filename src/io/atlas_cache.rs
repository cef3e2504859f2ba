//! The PSF atlas on disk: a built atlas's tables, keyed by a hash of everything
//! that shapes them, so that a `render`, a `batch` or a `campaign` of the same optics builds it
//! once.
//!
//! **The key** is the SHA-256 of [`FORMAT`], the build's identity ([`crate::BUILD_ID`]: the version and a digest of the sources), the builder (the CPU's f64
//! build or the named GPU adapter's f32 one: their tables differ by ~1e-6) and the atlas spec's
//! full `Debug` text: every field of [`AtlasSpec`] (the sensor, its wavefront, the collimator's
//! field table, the pupil offset, the bands, the colours and their weights, the pixel pitch, the
//! rotation, the frame, the nodes, the sampling, the pinhole), each float printed in Rust's
//! shortest round-trip form, so that any change of any input gives another key.
//!
//! **The file** `<key>.atlas` (little-endian): the magic `STARPLATE-ATLAS\n`, the format, the
//! key, the table's shape (nodes, oversampling, side, colours) and its geometry (the field
//! half-tangents, the principal point, tan θ per px, the origin, the colours' and the
//! reference's rms wavelengths), the summed-area tables as f64, and the SHA-256 of all that. It
//! is written atomically; on load every part is checked (magic, format, key, lengths, the
//! trailing hash), and a file that fails any check is reported as such and rebuilt, never
//! trusted. The camera is not stored: the caller sets the rig's, as after a build.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::error::{Error, Result};
use crate::io::atomic;
use crate::optics::atlas;
use crate::optics::atlas::{Atlas, AtlasSpec};
use crate::optics::geometry::Camera;

/// The file format's version: part of the key and of the header.
pub const FORMAT: u32 = 1;

const MAGIC: &[u8; 16] = b"STARPLATE-ATLAS\n";

/// Where atlases are cached, if anywhere.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum AtlasCache {
    /// No cache: every run builds its atlas (the library's default).
    #[default]
    Off,
    /// Atlases are kept in this folder.
    Dir(PathBuf),
}

impl AtlasCache {
    /// The user's cache: `$XDG_CACHE_HOME/starplate/atlas`, else `$HOME/.cache/starplate/atlas`
    /// (the XDG base-directory convention), else none.
    pub fn user() -> Self {
        let base = std::env::var_os("XDG_CACHE_HOME")
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
            .or_else(|| {
                std::env::var_os("HOME")
                    .filter(|v| !v.is_empty())
                    .map(|h| PathBuf::from(h).join(".cache"))
            });
        base.map_or(Self::Off, |b| Self::Dir(b.join("starplate").join("atlas")))
    }

    /// A `--atlas-cache` value: `off`, or a folder.
    pub fn parse(s: &str) -> Self {
        if s == "off" {
            Self::Off
        } else {
            Self::Dir(PathBuf::from(s))
        }
    }
}

/// What the cache did for one atlas.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CacheOutcome {
    /// Loaded from this file.
    Hit(PathBuf),
    /// Not there: built and stored at this file.
    Stored(PathBuf),
    /// There but not usable (the reason): built again and stored over it.
    Replaced(PathBuf, String),
}

/// The key of `spec` built by `builder` (`cpu`, or `gpu <adapter>`): hex SHA-256.
pub fn key(spec: &AtlasSpec, builder: &str) -> String {
    let mut h = Sha256::new();
    h.update(format!(
        "starplate atlas format {FORMAT}\nstarplate {}\nbuilder {builder}\n{spec:?}",
        crate::BUILD_ID
    ));
    hex(&h.finalize())
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// The file of key `key` in `dir`.
pub fn path(dir: &Path, key: &str) -> PathBuf {
    dir.join(format!("{key}.atlas"))
}

/// The atlas `a` (built for `key`) as the file holds it.
pub fn encode(a: &Atlas, key: &str) -> Vec<u8> {
    let mut v = Vec::with_capacity(200 + 8 * (a.sat.len() + a.colour_nm.len()));
    v.extend_from_slice(MAGIC);
    v.extend_from_slice(&FORMAT.to_le_bytes());
    v.extend_from_slice(key.as_bytes());
    for n in [
        a.nodes[0],
        a.nodes[1],
        a.oversample,
        a.side,
        a.colour_nm.len(),
        a.sat.len(),
    ] {
        v.extend_from_slice(&(n as u64).to_le_bytes());
    }
    let floats = [
        a.half_tan[0],
        a.half_tan[1],
        a.centre_px[0],
        a.centre_px[1],
        a.tan_per_px,
        a.origin_px,
        a.reference_colour_nm,
    ];
    for x in floats.iter().chain(&a.colour_nm).chain(&a.sat) {
        v.extend_from_slice(&x.to_le_bytes());
    }
    let digest = Sha256::digest(&v);
    v.extend_from_slice(&digest);
    v
}

/// Reads back [`encode`]'s bytes, checking every part against `key` (`Err` says which part
/// failed). The atlas gets a fresh id and the centred camera of its geometry.
pub fn decode(bytes: &[u8], key: &str) -> std::result::Result<Atlas, String> {
    if bytes.len() < MAGIC.len() + 4 + key.len() + 48 + 32 {
        return Err(format!("{} bytes: too short", bytes.len()));
    }
    let (body, digest) = bytes.split_at(bytes.len() - 32);
    if Sha256::digest(body).as_slice() != digest {
        return Err("the trailing SHA-256 does not match (a corrupt or truncated file)".into());
    }
    let mut at = 0usize;
    let mut take = |n: usize| {
        let s = &body[at.min(body.len())..(at + n).min(body.len())];
        at += n;
        s
    };
    if take(MAGIC.len()) != MAGIC {
        return Err("not a starplate atlas (magic)".into());
    }
    let format = u32::from_le_bytes(take(4).try_into().map_err(|_| "short header")?);
    if format != FORMAT {
        return Err(format!("format {format}, this build reads {FORMAT}"));
    }
    if take(key.len()) != key.as_bytes() {
        return Err("built for another key".into());
    }
    let mut u = || -> std::result::Result<usize, String> {
        let b: [u8; 8] = take(8).try_into().map_err(|_| "short header")?;
        usize::try_from(u64::from_le_bytes(b)).map_err(|_| "a size beyond this machine".into())
    };
    let (nx, ny, oversample, side, colours, sat_len) = (u()?, u()?, u()?, u()?, u()?, u()?);
    let expect = colours
        .checked_mul(nx * ny)
        .and_then(|n| n.checked_mul((side + 1) * (side + 1)));
    if nx < 2 || ny < 2 || side == 0 || oversample == 0 || colours == 0 || expect != Some(sat_len) {
        return Err(format!(
            "inconsistent shape: {nx} × {ny} nodes, side {side}, {colours} colours, {sat_len} table entries"
        ));
    }
    let rest = &body[at.min(body.len())..];
    if rest.len() != 8 * (7 + colours + sat_len) {
        return Err(format!(
            "{} bytes of values for {} expected",
            rest.len(),
            8 * (7 + colours + sat_len)
        ));
    }
    let f: Vec<f64> = rest
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    let tan_per_px = f[4];
    let centre_px = [f[2], f[3]];
    // The centred camera of the stored geometry (the caller sets the rig's, as after a build).
    let camera = Camera::centred(
        1.0,
        tan_per_px * 1e3,
        (2.0 * centre_px[0] + 1.0).round() as u32,
        (2.0 * centre_px[1] + 1.0).round() as u32,
    );
    Ok(Atlas {
        id: atlas::next_id(),
        nodes: [nx, ny],
        half_tan: [f[0], f[1]],
        centre_px,
        tan_per_px,
        oversample,
        side,
        origin_px: f[5],
        sat: f[7 + colours..].to_vec(),
        colour_nm: f[7..7 + colours].to_vec(),
        reference_colour_nm: f[6],
        camera,
    })
}

/// The atlas of `spec` from `dir` under `key`, or `build()` it and store it there. A file that
/// cannot be read or fails a check is rebuilt and replaced (the outcome says why); a cache
/// that cannot be written is an error naming the file.
pub fn load_or_build(
    dir: &Path,
    key: &str,
    build: impl FnOnce() -> Result<Atlas>,
) -> Result<(Atlas, CacheOutcome)> {
    let file = path(dir, key);
    let problem = match std::fs::read(&file) {
        Ok(bytes) => match decode(&bytes, key) {
            Ok(a) => return Ok((a, CacheOutcome::Hit(file))),
            Err(why) => Some(why),
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => Some(format!("unreadable: {e}")),
    };
    let a = build()?;
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        path: dir.to_owned(),
        source,
    })?;
    atomic::write_bytes_atomic(&file, &encode(&a, key))?;
    let outcome = match problem {
        None => CacheOutcome::Stored(file),
        Some(why) => CacheOutcome::Replaced(file, why),
    };
    Ok((a, outcome))
}
