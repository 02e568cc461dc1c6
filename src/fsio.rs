//! Files that are never half-written: atomic writes (temporary file, fsync, rename), and
//! line-oriented CSV logs that are flushed as they go.
//!
//! Used for checkpoints, reports, run folders and every other file `wac` writes. Touches only
//! [`crate::error`].

use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The temporary sibling a file is written to before the rename.
fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

/// Write `bytes` to `path` atomically: a reader sees the old file or the new one, never part.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let tmp = tmp_path(path);
    let result = (|| -> std::io::Result<()> {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        Ok(())
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err(Error::io(&tmp, e));
    }
    fs::rename(&tmp, path).map_err(|e| {
        let _ = fs::remove_file(&tmp);
        Error::io(path, e)
    })?;
    // Make the rename durable too (best effort: not every file system can sync a folder).
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if let Ok(d) = File::open(dir) {
        d.sync_all().ok();
    }
    Ok(())
}

/// Write `text` to `path` atomically.
pub fn write_atomic_str(path: &Path, text: &str) -> Result<()> {
    write_atomic(path, text.as_bytes())
}

/// Serialise `value` as pretty JSON and write it atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::Other(format!("{}: cannot serialise: {e}", path.display())))?;
    write_atomic_str(path, &(text + "\n"))
}

/// Replace the directory `dst` by `src` as atomically as the file system allows: `dst` is
/// moved aside, `src` renamed into place, the old one removed. A crash in between leaves
/// either the old or the new directory under a known name.
pub fn replace_dir(src: &Path, dst: &Path) -> Result<()> {
    let old = tmp_path(dst);
    if dst.exists() {
        if old.exists() {
            fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
        }
        fs::rename(dst, &old).map_err(|e| Error::io(dst, e))?;
    }
    fs::rename(src, dst).map_err(|e| Error::io(dst, e))?;
    if old.exists() {
        fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
    }
    Ok(())
}

/// A CSV file written a row at a time; each row is flushed to the OS so nothing is lost if
/// the process dies.
pub struct CsvLog {
    path: PathBuf,
    out: BufWriter<File>,
}

impl CsvLog {
    /// Create (truncate) `path` and write the header.
    pub fn create(path: &Path, header: &str) -> Result<CsvLog> {
        let f = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut log = CsvLog {
            path: path.to_path_buf(),
            out: BufWriter::new(f),
        };
        log.row(header)?;
        Ok(log)
    }

    /// Open `path` for appending (resuming a run); the header must already be there.
    pub fn append(path: &Path) -> Result<CsvLog> {
        let f = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        Ok(CsvLog {
            path: path.to_path_buf(),
            out: BufWriter::new(f),
        })
    }

    /// Write one line (without its newline) and flush it.
    pub fn row(&mut self, line: &str) -> Result<()> {
        writeln!(self.out, "{line}")
            .and_then(|_| self.out.flush())
            .map_err(|e| Error::io(&self.path, e))
    }

    /// Flush and sync to disk.
    pub fn sync(&mut self) -> Result<()> {
        self.out
            .flush()
            .and_then(|_| self.out.get_ref().sync_all())
            .map_err(|e| Error::io(&self.path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/report.json");
        write_atomic_str(&p, "one").unwrap();
        write_atomic_str(&p, "two").unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "two");
        let names: Vec<_> = fs::read_dir(p.parent().unwrap()).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn directories_are_replaced_whole() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("new"), dir.path().join("latest"));
        fs::create_dir(&a).unwrap();
        fs::write(a.join("x"), "1").unwrap();
        replace_dir(&a, &b).unwrap();
        fs::create_dir(&a).unwrap();
        fs::write(a.join("x"), "2").unwrap();
        replace_dir(&a, &b).unwrap();
        assert_eq!(fs::read_to_string(b.join("x")).unwrap(), "2");
        assert!(!a.exists());
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn csv_rows_survive_without_drop() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.csv");
        let mut log = CsvLog::create(&p, "a,b").unwrap();
        log.row("1,2").unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "a,b\n1,2\n");
        std::mem::forget(log);
        let mut log = CsvLog::append(&p).unwrap();
        log.row("3,4").unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "a,b\n1,2\n3,4\n");
    }
}
