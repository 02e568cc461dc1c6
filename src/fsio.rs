//! Every file `wac` writes, written the way its path asks for: atomically when the path is (or
//! will be) a regular file, in place when it is a device, a FIFO or a socket.
//!
//! One function decides ([`Output::create`]), by what the path names when the write starts:
//!
//! | the path is | what `wac` does |
//! |---|---|
//! | absent, or a regular file | writes `<name>.tmp<pid>` beside it, fsyncs, renames it over the path, fsyncs the folder |
//! | a symlink | follows it (every hop) and treats the target as above, in the target's folder; the link stays a link |
//! | a character device (`/dev/null`), a FIFO, a Unix socket | opens it and writes in place, streaming: never renamed over, nothing created beside it |
//! | `-` (where a command allows it) | standard output, streaming |
//! | a directory | an error naming the path |
//! | a block device | an error naming the path (`wac` never writes to a disk device) |
//!
//! A FIFO blocks the writer until a reader opens the other end, as it does for any program.
//! Directories that must exist go through [`ensure_dir`], which names a path that is in the way.
//! Checkpoint folders are swapped in whole by [`replace_dir`], the only other rename here.
//! [`FolderLock`] keeps a run folder to one process; [`truncate_to`] and [`remove_tmp_files`]
//! put a run folder back as its last checkpoint left it. A fail point (`WAC_FAIL_WRITES_AFTER`,
//! see `failpoint`) makes writes fail as on a full disk, for the reliability tests.
//! [`CsvLog`] keeps a run folder's line-oriented logs, flushed row by row.
//!
//! Nothing outside this module calls `rename` or creates an output file itself.

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// What a path names, as far as writing to it is concerned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathKind {
    /// Nothing there yet (or a dangling symlink, once resolved).
    Absent,
    /// A regular file.
    Regular,
    /// A directory.
    Directory,
    /// A character device, e.g. `/dev/null` or a terminal.
    CharDevice,
    /// A named pipe.
    Fifo,
    /// A Unix domain socket.
    Socket,
    /// A block device.
    BlockDevice,
}

impl PathKind {
    /// A short name for messages.
    pub fn name(self) -> &'static str {
        match self {
            PathKind::Absent => "absent",
            PathKind::Regular => "a regular file",
            PathKind::Directory => "a directory",
            PathKind::CharDevice => "a character device",
            PathKind::Fifo => "a FIFO",
            PathKind::Socket => "a socket",
            PathKind::BlockDevice => "a block device",
        }
    }

    /// Written in place (streaming) rather than replaced.
    pub fn is_stream(self) -> bool {
        matches!(
            self,
            PathKind::CharDevice | PathKind::Fifo | PathKind::Socket
        )
    }

    fn of(t: fs::FileType) -> PathKind {
        #[cfg(unix)]
        {
            use std::os::unix::fs::FileTypeExt;
            if t.is_char_device() {
                return PathKind::CharDevice;
            }
            if t.is_fifo() {
                return PathKind::Fifo;
            }
            if t.is_socket() {
                return PathKind::Socket;
            }
            if t.is_block_device() {
                return PathKind::BlockDevice;
            }
        }
        if t.is_dir() {
            PathKind::Directory
        } else if t.is_file() {
            PathKind::Regular
        } else {
            // Not reachable on Unix once the symlinks are followed; elsewhere, in place.
            PathKind::CharDevice
        }
    }
}

/// `-`: standard output, where a command takes it for a file.
pub fn is_stdout(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// Where a write to `path` really goes and what is there: symlinks are followed hop by hop
/// (at most 40), so a dangling link resolves to the absent path it points to.
pub fn resolve(path: &Path) -> Result<(PathBuf, PathKind)> {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        let meta = match fs::symlink_metadata(&p) {
            Ok(m) => m,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok((p, PathKind::Absent)),
            Err(e) => return Err(Error::io(&p, e)),
        };
        if !meta.file_type().is_symlink() {
            return Ok((p, PathKind::of(meta.file_type())));
        }
        // The kernel's view first: it also follows the "magic" links of /proc/self/fd, whose
        // text (`pipe:[1234]`) is not a path.
        match fs::metadata(&p) {
            Ok(m) if !m.file_type().is_file() && !m.file_type().is_dir() => {
                return Ok((p, PathKind::of(m.file_type())));
            }
            Ok(_) => {
                let real = fs::canonicalize(&p).map_err(|e| Error::io(&p, e))?;
                let kind = PathKind::of(
                    fs::metadata(&real)
                        .map_err(|e| Error::io(&real, e))?
                        .file_type(),
                );
                return Ok((real, kind));
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(Error::io(&p, e)),
        }
        // Dangling: follow the link's text relative to the link's folder.
        let target = fs::read_link(&p).map_err(|e| Error::io(&p, e))?;
        p = match p.parent() {
            Some(dir) if target.is_relative() => dir.join(target),
            _ => target,
        };
    }
    Err(Error::Input(format!(
        "{}: too many levels of symbolic links",
        path.display()
    )))
}

/// Make sure `dir` is a folder (creating it and its parents if needed); a file, device or FIFO
/// in the way is an error that names it. A symlink to a folder is a folder.
pub fn ensure_dir(dir: &Path) -> Result<()> {
    match fs::metadata(dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(m) => Err(Error::Input(format!(
            "{}: is {}, a folder is expected",
            dir.display(),
            PathKind::of(m.file_type()).name()
        ))),
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
        }
        Err(e) => Err(Error::io(dir, e)),
    }
}

/// The temporary sibling a file is written to before the rename, named after the process so
/// that two writers never share one.
pub fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

enum Sink {
    /// A temporary file that becomes `dest` on commit.
    Atomic {
        tmp: PathBuf,
        dest: PathBuf,
        out: BufWriter<File>,
    },
    /// Written where it is: a device, FIFO, socket or standard output.
    Stream(BufWriter<Box<dyn Write + Send>>),
    /// Committed or failed.
    Done,
}

/// An output file being written: bytes go in through [`Write`], and [`Output::commit`] makes
/// them final. Dropped without a commit, a regular file's temporary is removed and the old
/// file (if any) stays as it was.
pub struct Output {
    /// The path as the user gave it (for messages).
    path: PathBuf,
    sink: Sink,
}

impl Output {
    /// Start writing `path`, the way its kind asks for (the module's table). `-` is a file
    /// named `-` here; see [`Output::create_arg`].
    pub fn create(path: &Path) -> Result<Output> {
        let (real, kind) = resolve(path)?;
        let sink = match kind {
            PathKind::Absent | PathKind::Regular => {
                if let Some(dir) = real.parent().filter(|d| !d.as_os_str().is_empty()) {
                    ensure_dir(dir)?;
                }
                if real.file_name().is_none() {
                    return Err(Error::Input(format!("{}: not a file name", path.display())));
                }
                let tmp = tmp_path(&real);
                let file = File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
                Sink::Atomic {
                    tmp,
                    dest: real,
                    out: BufWriter::new(file),
                }
            }
            PathKind::CharDevice | PathKind::Fifo => {
                let file = OpenOptions::new()
                    .write(true)
                    .open(&real)
                    .map_err(|e| Error::io(path, e))?;
                Sink::Stream(BufWriter::new(Box::new(file)))
            }
            PathKind::Socket => Sink::Stream(BufWriter::new(open_socket(path, &real)?)),
            PathKind::Directory | PathKind::BlockDevice => {
                return Err(Error::Input(format!(
                    "{}: is {}, a file is expected",
                    path.display(),
                    kind.name()
                )));
            }
        };
        Ok(Output {
            path: path.to_path_buf(),
            sink,
        })
    }

    /// As [`Output::create`], but `-` means standard output.
    pub fn create_arg(path: &Path) -> Result<Output> {
        if is_stdout(path) {
            Ok(Output::stdout())
        } else {
            Output::create(path)
        }
    }

    /// Standard output, streaming.
    pub fn stdout() -> Output {
        Output {
            path: PathBuf::from("-"),
            sink: Sink::Stream(BufWriter::new(Box::new(io::stdout()))),
        }
    }

    /// The path as given.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Written in place (device, FIFO, socket, standard output) rather than replaced.
    pub fn is_stream(&self) -> bool {
        matches!(self.sink, Sink::Stream(_))
    }

    /// Make the bytes final: a regular file is synced and renamed over its path (and the folder
    /// synced); a stream is flushed.
    pub fn commit(mut self) -> Result<()> {
        match std::mem::replace(&mut self.sink, Sink::Done) {
            Sink::Atomic { tmp, dest, out } => {
                let result = failpoint()
                    .and_then(|_| out.into_inner().map_err(|e| e.into_error()))
                    .and_then(|f| f.sync_all());
                if let Err(e) = result {
                    let _ = fs::remove_file(&tmp);
                    return Err(Error::io(&tmp, e));
                }
                if let Err(e) = fs::rename(&tmp, &dest) {
                    let _ = fs::remove_file(&tmp);
                    return Err(Error::io(&dest, e));
                }
                sync_parent(&dest);
                Ok(())
            }
            Sink::Stream(mut out) => out.flush().map_err(|e| Error::io(&self.path, e)),
            Sink::Done => Ok(()),
        }
    }
}

impl Write for Output {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        match &mut self.sink {
            Sink::Atomic { out, .. } => out.write(buf),
            Sink::Stream(out) => out.write(buf),
            Sink::Done => Err(io::Error::other("output already committed")),
        }
    }

    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        match &mut self.sink {
            Sink::Atomic { out, .. } => out.write_all(buf),
            Sink::Stream(out) => out.write_all(buf),
            Sink::Done => Err(io::Error::other("output already committed")),
        }
    }

    fn flush(&mut self) -> io::Result<()> {
        match &mut self.sink {
            Sink::Atomic { out, .. } => out.flush(),
            Sink::Stream(out) => out.flush(),
            Sink::Done => Ok(()),
        }
    }
}

impl Drop for Output {
    fn drop(&mut self) {
        match std::mem::replace(&mut self.sink, Sink::Done) {
            Sink::Atomic { tmp, out, .. } => {
                drop(out);
                let _ = fs::remove_file(tmp);
            }
            Sink::Stream(mut out) => {
                let _ = out.flush();
            }
            Sink::Done => {}
        }
    }
}

#[cfg(unix)]
fn open_socket(path: &Path, real: &Path) -> Result<Box<dyn Write + Send>> {
    let s = std::os::unix::net::UnixStream::connect(real).map_err(|e| Error::io(path, e))?;
    Ok(Box::new(s))
}

#[cfg(not(unix))]
fn open_socket(path: &Path, _real: &Path) -> Result<Box<dyn Write + Send>> {
    Err(Error::Input(format!(
        "{}: sockets are not supported here",
        path.display()
    )))
}

/// Make the entries of `dir` durable (best effort: not every file system can sync a folder).
pub fn sync_dir(dir: &Path) {
    if let Ok(d) = File::open(dir) {
        d.sync_all().ok();
    }
}

/// Make a rename durable (best effort: not every file system can sync a folder).
fn sync_parent(path: &Path) {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if let Ok(d) = File::open(dir) {
        d.sync_all().ok();
    }
}

/// Write `bytes` to `path`: atomically for a regular file (a reader sees the old file or the
/// new one, never part), in place for a device, FIFO or socket.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut out = Output::create(path)?;
    out.write_all(bytes).map_err(|e| Error::io(path, e))?;
    out.commit()
}

/// Write `text` to `path` as [`write_atomic`] does.
pub fn write_atomic_str(path: &Path, text: &str) -> Result<()> {
    write_atomic(path, text.as_bytes())
}

/// Serialise `value` as pretty JSON and write it as [`write_atomic`] does.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::Other(format!("{}: cannot serialise: {e}", path.display())))?;
    write_atomic_str(path, &(text + "\n"))
}

/// Replace the directory `dst` by `src` as atomically as the file system allows: `dst` is
/// moved aside to `.<name>.old`, `src` renamed into place, the old one removed, the parent
/// synced. A crash in between leaves the old directory at `.<name>.old` and the new one at
/// `src`; calling `replace_dir` again with the same paths finishes the job (it is idempotent:
/// with `src` gone, it only removes the old one).
pub fn replace_dir(src: &Path, dst: &Path) -> Result<()> {
    let old = old_dir_path(dst);
    if src.exists() {
        if dst.exists() {
            if old.exists() {
                fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
            }
            fs::rename(dst, &old).map_err(|e| Error::io(dst, e))?;
        }
        fs::rename(src, dst).map_err(|e| Error::io(dst, e))?;
        sync_parent(dst);
    }
    if old.exists() {
        fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
    }
    Ok(())
}

/// Where [`replace_dir`] keeps the directory it replaces until the new one is in place.
pub fn old_dir_path(dst: &Path) -> PathBuf {
    let name = dst.file_name().unwrap_or_default().to_string_lossy();
    dst.with_file_name(format!(".{name}.old"))
}

/// Is `name` a temporary of this module ([`tmp_path`]: `<name>.tmp<pid>`)?
pub fn is_tmp_name(name: &str) -> bool {
    name.rsplit_once(".tmp")
        .is_some_and(|(_, pid)| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

/// Remove the temporaries ([`is_tmp_name`]) a killed writer left in `dir` (not recursive);
/// returns how many. Only for a folder this process owns (a held [`FolderLock`]).
pub fn remove_tmp_files(dir: &Path) -> Result<usize> {
    let Ok(entries) = fs::read_dir(dir) else {
        return Ok(0);
    };
    let mut n = 0;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if is_tmp_name(&name) && e.file_type().is_ok_and(|t| t.is_file()) {
            fs::remove_file(e.path()).map_err(|err| Error::io(e.path(), err))?;
            n += 1;
        }
    }
    Ok(n)
}

/// Cut the regular file at `path` back to `len` bytes and sync it (a resumed run's logs lose
/// the rows written after its checkpoint). An error if the file is shorter than `len`.
pub fn truncate_to(path: &Path, len: u64) -> Result<()> {
    let f = OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    let have = f.metadata().map_err(|e| Error::io(path, e))?.len();
    if have < len {
        return Err(Error::Input(format!(
            "{}: {have} bytes, shorter than the {len} bytes it had at the checkpoint (rows were lost)",
            path.display()
        )));
    }
    if have > len {
        f.set_len(len)
            .and_then(|_| f.sync_all())
            .map_err(|e| Error::io(path, e))?;
    }
    Ok(())
}

/// An advisory lock on a folder: the file `wac.lock` in it, locked (`flock`) for as long as
/// this value lives, holding the owner's pid. The kernel releases it when the process ends,
/// however it ends (exit, panic, SIGKILL), so a stale lock cannot outlive its holder.
#[derive(Debug)]
pub struct FolderLock {
    _file: File,
    path: PathBuf,
}

/// The lock file of a folder.
pub const LOCK_FILE: &str = "wac.lock";

impl FolderLock {
    /// Lock `dir` (which must exist), or a one-line error naming the pid of the process that
    /// holds it.
    pub fn acquire(dir: &Path) -> Result<FolderLock> {
        use std::io::{Read, Seek};
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        // A lock this process took and released can still be held for a moment by a child
        // another thread is starting (fork copies the descriptor; close-on-exec drops it only
        // at exec): when the file names this process, try again for up to 250 ms.
        let mut tries = 0;
        loop {
            match file.try_lock() {
                Ok(()) => break,
                Err(fs::TryLockError::WouldBlock) => {
                    let mut text = String::new();
                    let _ = file.seek(io::SeekFrom::Start(0));
                    let _ = file.read_to_string(&mut text);
                    let pid = text.trim();
                    if pid == std::process::id().to_string() && tries < 50 {
                        tries += 1;
                        std::thread::sleep(std::time::Duration::from_millis(5));
                        continue;
                    }
                    let holder = if pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
                        "another process".to_string()
                    } else {
                        format!("process {pid}")
                    };
                    return Err(Error::Input(format!(
                        "{}: in use by {holder} (lock {}); wait for it to end, or choose another --out",
                        dir.display(),
                        path.display()
                    )));
                }
                Err(fs::TryLockError::Error(e)) => return Err(Error::io(&path, e)),
            }
        }
        file.set_len(0)
            .and_then(|_| file.seek(io::SeekFrom::Start(0)))
            .and_then(|_| writeln!(file, "{}", std::process::id()))
            .and_then(|_| file.flush())
            .map_err(|e| Error::io(&path, e))?;
        Ok(FolderLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The fail point of the reliability tests: with `WAC_FAIL_WRITES_AFTER=N` in the environment,
/// the first N writes (an atomic file's commit, a CSV row, a sync) succeed and every later one
/// fails with "No space left on device", as on a disk that filled up. Without the variable
/// nothing fails. Documented in docs/reliability.md; read once per process.
fn failpoint() -> io::Result<()> {
    use std::sync::OnceLock;
    use std::sync::atomic::{AtomicU64, Ordering};
    static AFTER: OnceLock<Option<u64>> = OnceLock::new();
    static COUNT: AtomicU64 = AtomicU64::new(0);
    let after = AFTER.get_or_init(|| {
        std::env::var("WAC_FAIL_WRITES_AFTER")
            .ok()
            .and_then(|v| v.trim().parse().ok())
    });
    match after {
        Some(n) if COUNT.fetch_add(1, Ordering::Relaxed) >= *n => {
            Err(io::Error::from_raw_os_error(28))
        }
        _ => Ok(()),
    }
}

/// A CSV file written a row at a time; each row is flushed to the OS so nothing is lost if
/// the process dies.
pub struct CsvLog {
    path: PathBuf,
    out: BufWriter<File>,
    /// Bytes in the file (written so far, flushed or not).
    len: u64,
}

impl CsvLog {
    /// Create (truncate) `path` and write the header.
    pub fn create(path: &Path, header: &str) -> Result<CsvLog> {
        let f = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut log = CsvLog {
            path: path.to_path_buf(),
            out: BufWriter::new(f),
            len: 0,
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
        let len = f.metadata().map_err(|e| Error::io(path, e))?.len();
        Ok(CsvLog {
            path: path.to_path_buf(),
            out: BufWriter::new(f),
            len,
        })
    }

    /// Write one line (without its newline) and flush it.
    pub fn row(&mut self, line: &str) -> Result<()> {
        failpoint()
            .and_then(|_| writeln!(self.out, "{line}"))
            .and_then(|_| self.out.flush())
            .map_err(|e| Error::io(&self.path, e))?;
        self.len += line.len() as u64 + 1;
        Ok(())
    }

    /// Bytes in the file once flushed (a checkpoint records it; a resume cuts back to it).
    pub fn len(&self) -> u64 {
        self.len
    }

    /// True when nothing was written, not even a header.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Flush and sync to disk.
    pub fn sync(&mut self) -> Result<()> {
        failpoint()
            .and_then(|_| self.out.flush())
            .and_then(|_| self.out.get_ref().sync_all())
            .map_err(|e| Error::io(&self.path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<_> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/report.json");
        write_atomic_str(&p, "one").unwrap();
        write_atomic_str(&p, "two").unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "two");
        assert_eq!(names(p.parent().unwrap()), ["report.json"]);
    }

    #[test]
    fn an_uncommitted_output_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.csv");
        write_atomic_str(&p, "old").unwrap();
        let mut out = Output::create(&p).unwrap();
        out.write_all(b"half of the new").unwrap();
        drop(out);
        assert_eq!(fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(names(dir.path()), ["a.csv"]);
    }

    #[cfg(unix)]
    #[test]
    fn a_symlink_stays_a_link_and_its_target_is_replaced_in_its_own_folder() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        fs::create_dir_all(&a).unwrap();
        fs::create_dir_all(&b).unwrap();
        let target = b.join("data.csv");
        fs::write(&target, "old").unwrap();
        let link = a.join("link.csv");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        write_atomic_str(&link, "new").unwrap();
        assert!(
            fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(fs::read_to_string(&target).unwrap(), "new");
        assert_eq!(names(&a), ["link.csv"]);
        assert_eq!(names(&b), ["data.csv"]);
        // A dangling relative link: the file appears where it points.
        let dangling = a.join("later.csv");
        std::os::unix::fs::symlink("../b/later.csv", &dangling).unwrap();
        write_atomic_str(&dangling, "x").unwrap();
        assert_eq!(fs::read_to_string(b.join("later.csv")).unwrap(), "x");
        assert!(
            fs::symlink_metadata(&dangling)
                .unwrap()
                .file_type()
                .is_symlink()
        );
    }

    #[cfg(unix)]
    #[test]
    fn a_fifo_is_written_in_place_and_stays_a_fifo() {
        use std::os::unix::fs::FileTypeExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pipe");
        let c = std::ffi::CString::new(p.to_str().unwrap()).unwrap();
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let reader = {
            let p = p.clone();
            std::thread::spawn(move || fs::read_to_string(p).unwrap())
        };
        write_atomic_str(&p, "through the pipe").unwrap();
        assert_eq!(reader.join().unwrap(), "through the pipe");
        assert!(fs::symlink_metadata(&p).unwrap().file_type().is_fifo());
        assert_eq!(names(dir.path()), ["pipe"]);
    }

    #[cfg(unix)]
    #[test]
    fn a_character_device_is_written_in_place() {
        use std::os::unix::fs::FileTypeExt;
        // /dev/null exists everywhere; writing to it must not replace it. (The test of a
        // device made with mknod, which needs root, is in tests/special_files.rs.)
        let p = Path::new("/dev/null");
        write_atomic_str(p, "nothing").unwrap();
        assert!(fs::metadata(p).unwrap().file_type().is_char_device());
    }

    #[cfg(unix)]
    #[test]
    fn a_socket_is_written_in_place() {
        use std::io::Read;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sock");
        let listener = std::os::unix::net::UnixListener::bind(&p).unwrap();
        let reader = std::thread::spawn(move || {
            let (mut s, _) = listener.accept().unwrap();
            let mut text = String::new();
            s.read_to_string(&mut text).unwrap();
            text
        });
        write_atomic_str(&p, "over the socket").unwrap();
        assert_eq!(reader.join().unwrap(), "over the socket");
        assert_eq!(names(dir.path()), ["sock"]);
    }

    #[test]
    fn a_directory_where_a_file_is_expected_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let e = write_atomic_str(dir.path(), "x").unwrap_err().to_string();
        assert!(e.contains(&dir.path().display().to_string()), "{e}");
        assert!(e.contains("is a directory, a file is expected"), "{e}");
    }

    #[test]
    fn ensure_dir_names_a_file_in_the_way() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("f");
        fs::write(&f, "").unwrap();
        let e = ensure_dir(&f).unwrap_err().to_string();
        assert!(e.contains("is a regular file, a folder is expected"), "{e}");
        ensure_dir(&dir.path().join("x/y")).unwrap();
        assert!(dir.path().join("x/y").is_dir());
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
