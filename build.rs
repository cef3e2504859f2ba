//! Build script: `STARPLATE_SOURCE_DIGEST`, a 64-bit FNV-1a digest of every file under `src/`,
//! `shaders/` and `assets/` (paths and contents, in sorted order), so that results cached on
//! disk (budget trials, PSF atlases) are tied to the code that made them, not only to the
//! crate's version number. FNV-1a (Fowler, Noll, Vo) is used because it is the same on every
//! machine and compiler, so shards built from one commit anywhere agree.

use std::path::{Path, PathBuf};

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            files(&p, out);
        } else {
            out.push(p);
        }
    }
}

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    let mut all = Vec::new();
    for d in ["src", "shaders", "assets"] {
        println!("cargo:rerun-if-changed={d}");
        files(&root.join(d), &mut all);
    }
    all.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h ^= u64::from(*b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for p in &all {
        let rel = p.strip_prefix(&root).unwrap_or(p);
        eat(rel.to_string_lossy().replace('\\', "/").as_bytes());
        eat(&[0]);
        eat(&std::fs::read(p).unwrap_or_default());
        eat(&[0]);
    }
    println!("cargo:rustc-env=STARPLATE_SOURCE_DIGEST={h:016x}");
}
