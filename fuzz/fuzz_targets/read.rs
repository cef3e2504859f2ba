//! The frame readers the centroider uses (FITS through cfitsio, PNG, EXR) on arbitrary bytes:
//! the first byte picks the format, the rest is the file.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&kind, body)) = data.split_first() else {
        return;
    };
    let ext = ["fits", "png", "exr"][usize::from(kind % 3)];
    let dir = tempfile::tempdir().expect("a temporary folder");
    let path = dir.path().join(format!("frame.{ext}"));
    std::fs::write(&path, body).expect("writing the input");
    if let Ok(f) = starplate::io::read::read_frame(&path) {
        assert!(f.width > 0 && f.height > 0);
    }
});
