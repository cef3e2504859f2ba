//! Atomic file writes: write under a temporary name in the same folder, sync, then rename, so
//! that an interrupted run never leaves a truncated file under its final name. Inside
//! [`deferring_sync`] the sync comes after the rename (the caller's): a killed process still
//! leaves whole files, but a power loss may leave a truncated one that the caller has not yet
//! recorded (the batch lists a file in its manifest only after its sync; resume re-renders
//! whatever does not verify). Folders are not synced.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The temporary name used while `path` is being written (hidden, same folder, per process).
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

thread_local! {
    /// Inside [`deferring_sync`]: the files renamed into place without their sync yet.
    static DEFERRED: std::cell::RefCell<Option<Vec<PathBuf>>> =
        const { std::cell::RefCell::new(None) };
}

/// Runs `f` with this thread's atomic writes renamed into place *before* they are synced, and
/// returns, with `f`'s result, the files written so. The caller must [`sync_files`] them
/// before it records them anywhere as written (the batch's manifest): a killed process loses
/// nothing either way (the data is in the page cache), and after a power loss an unsynced
/// file is one the manifest does not list yet. The batch writer hands the syncs to a thread of
/// their own, so that disk latency does not hold up the next frame's files (BENCHMARKS.md).
/// A nested call returns its own files (its caller syncs them); the outer call's list goes on
/// after it. If `f` panics, this thread's writes sync at once again.
pub fn deferring_sync<T>(f: impl FnOnce() -> T) -> (T, Vec<PathBuf>) {
    /// Puts the outer state back on the way out, a panic included.
    struct Restore(Option<Option<Vec<PathBuf>>>);
    impl Drop for Restore {
        fn drop(&mut self) {
            if let Some(outer) = self.0.take() {
                DEFERRED.with(|d| *d.borrow_mut() = outer);
            }
        }
    }
    let mut restore = Restore(Some(DEFERRED.with(|d| d.replace(Some(Vec::new())))));
    let out = f();
    let outer = restore.0.take().expect("set above");
    let files = DEFERRED.with(|d| d.replace(outer)).unwrap_or_default();
    (out, files)
}

/// Syncs `files` (each to disk, by path).
pub fn sync_files(files: &[PathBuf]) -> Result<()> {
    for p in files {
        std::fs::File::open(p)
            .and_then(|f| f.sync_all())
            .map_err(|source| Error::Io {
                path: p.clone(),
                source,
            })?;
    }
    Ok(())
}

/// Runs `write` on a temporary path, syncs it, and renames it to `path` (inside
/// [`deferring_sync`], renames it and leaves the sync to the caller). On any error the
/// temporary file is removed and `path` is left as it was.
pub fn write_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = temp_path(path);
    let io = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let _ = std::fs::remove_file(&tmp);
    let deferred = DEFERRED.with(|d| d.borrow().is_some());
    let result = write(&tmp).and_then(|()| {
        if !deferred {
            std::fs::File::open(&tmp)
                .and_then(|f| f.sync_all())
                .map_err(io)?;
        }
        std::fs::rename(&tmp, path).map_err(io)?;
        if deferred {
            DEFERRED.with(|d| d.borrow_mut().as_mut().map(|v| v.push(path.to_owned())));
        }
        Ok(())
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes `bytes` to `path` atomically.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |tmp| {
        std::fs::write(tmp, bytes).map_err(|source| Error::Io {
            path: tmp.to_owned(),
            source,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        let r = write_atomic(&p, |tmp| {
            std::fs::write(tmp, b"half").unwrap();
            Err(Error::Invalid {
                key: "k".into(),
                message: "boom".into(),
            })
        });
        assert!(r.is_err());
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            0,
            "no final and no temp file"
        );
        write_bytes_atomic(&p, b"whole").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"whole");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn deferred_syncs_list_exactly_the_files_written_inside() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        write_bytes_atomic(&a, b"before").unwrap();
        let (r, files) = deferring_sync(|| write_bytes_atomic(&b, b"inside"));
        r.unwrap();
        assert_eq!(files, vec![b.clone()]);
        assert_eq!(std::fs::read(&b).unwrap(), b"inside");
        sync_files(&files).unwrap();
        // Outside again: syncing at once, nothing listed.
        let ((), none) = deferring_sync(|| ());
        assert!(none.is_empty());
        // A panic inside leaves later writes syncing at once (not listed anywhere).
        let c = dir.path().join("c");
        let caught = std::panic::catch_unwind(|| {
            deferring_sync(|| {
                write_bytes_atomic(&c, b"x").unwrap();
                panic!("inside");
            })
        });
        assert!(caught.is_err());
        assert!(DEFERRED.with(|d| d.borrow().is_none()));
        // Nested: each call lists its own files.
        let (d, e) = (dir.path().join("d"), dir.path().join("e"));
        let ((((), inner), ()), outer) = deferring_sync(|| {
            let r = deferring_sync(|| write_bytes_atomic(&d, b"d").unwrap());
            write_bytes_atomic(&e, b"e").unwrap();
            (r, ())
        });
        assert_eq!((inner, outer), (vec![d], vec![e]));
        let missing = [dir.path().join("missing")];
        assert!(sync_files(&missing).is_err());
    }
}
