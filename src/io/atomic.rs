//! Atomic file writes: write under a temporary name in the same folder, then rename, so that an
//! interrupted run never leaves a truncated file under its final name.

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
pub fn deferring_sync<T>(f: impl FnOnce() -> T) -> (T, Vec<PathBuf>) {
    let outer = DEFERRED.with(|d| d.replace(Some(Vec::new())));
    let out = f();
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
        let missing = [dir.path().join("missing")];
        assert!(sync_files(&missing).is_err());
    }
}
