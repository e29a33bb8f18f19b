//! Files that appear whole or not at all, for the cache and the output directory alike.
//!
//! A file is written to a temporary beside it, fsynced and renamed into place, so a reader sees
//! nothing or the complete file and `kill -9` leaves at most a temporary. Writers on several
//! hosts share directories (a cache or an output directory on a network file system, Slurm
//! tasks): a temporary's name carries the host as well as the process, and it is created
//! exclusively, so two writers never share one.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

/// Whether [`write()`] fsyncs the directory after the rename.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DirSync {
    /// Now: the file survives a power cut once `write` returns.
    Now,
    /// Left to the caller, which syncs each directory once after writing many files into it.
    Later,
    /// Neither the file nor its directory is synced: for files that may be lost and that a
    /// reader verifies (a crash leaves the old file, none, or one that fails its check).
    Never,
}

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes `bytes` to `path` atomically, creating the parent directories. On failure the
/// temporary is removed and `path` is unchanged.
pub fn write(path: &Path, bytes: &[u8], sync: DirSync) -> std::io::Result<()> {
    write_named(path, bytes, sync, || temp_path(path))
}

fn write_named(
    path: &Path,
    bytes: &[u8],
    sync: DirSync,
    mut temp: impl FnMut() -> PathBuf,
) -> std::io::Result<()> {
    let dir = dir_of(path);
    fs::create_dir_all(dir)?;
    // A name already taken (a crash's leftover under a reused pid, or a counter clash) is
    // never written into: another name is drawn.
    let (tmp, mut f) = (|| {
        let mut last = None;
        for _ in 0..8 {
            let tmp = temp();
            match fs::File::options().write(true).create_new(true).open(&tmp) {
                Ok(f) => return Ok((tmp, f)),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = Some(e),
                Err(e) => return Err(e),
            }
        }
        Err(last.expect("eight attempts"))
    })()?;
    let result = (|| {
        f.write_all(bytes)?;
        if sync != DirSync::Never {
            f.sync_all()?;
        }
        drop(f);
        fs::rename(&tmp, path)?;
        if sync == DirSync::Now {
            fs::File::open(dir)?.sync_all()?;
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Creates `path` holding `bytes`, unless it exists (`Ok(false)`): a temporary with the bytes
/// is hard-linked into place, so the file never exists empty, even when its writer is killed
/// between creating and writing it (a lock whose holder cannot be read could only be judged by
/// its age). Where hard links are not supported, the file is created exclusively and written.
pub fn create_new_with(path: &Path, bytes: &[u8]) -> std::io::Result<bool> {
    let tmp = temp_path(path);
    let linked = fs::File::options()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .and_then(|mut f| f.write_all(bytes))
        .and_then(|()| fs::hard_link(&tmp, path));
    let _ = fs::remove_file(&tmp);
    match linked {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(false),
        Err(_) => match fs::File::options().write(true).create_new(true).open(path) {
            Ok(mut f) => f.write_all(bytes).map(|()| true),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(false),
            Err(e) => Err(e),
        },
    }
}

/// The directory `path` is in; `.` for a bare file name, whose parent is the empty path (which
/// cannot be opened to sync).
fn dir_of(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// A fresh temporary name beside `path`.
fn temp_path(path: &Path) -> PathBuf {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(temp_name(name, hostname(), std::process::id(), n, nanos))
}

/// `.{name}.{host}.{pid}.{n}.{nanos}.tmp`: hidden, and told apart by host, process, counter and
/// time.
fn temp_name(name: &str, host: &str, pid: u32, n: u64, nanos: u32) -> String {
    format!(".{name}.{}.{pid}.{n}.{nanos}.tmp", file_safe(host))
}

/// True for the name of a temporary of [`write()`] (a writer at work, or a crash's leftover).
pub fn is_temporary(name: &str) -> bool {
    name.starts_with('.') && name.ends_with(".tmp")
}

/// This host's name, read once.
pub fn hostname() -> &'static str {
    static HOST: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    HOST.get_or_init(|| {
        fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|s| s.trim().to_string())
            .or_else(|_| std::env::var("HOSTNAME"))
            .unwrap_or_else(|_| "localhost".into())
    })
}

/// A host name as it may appear in a file name.
pub fn file_safe(h: &str) -> String {
    h.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_hosts_with_one_pid_never_share_a_temporary() {
        let a = temp_name("frame_0001.ply", "node01", 4242, 7, 99);
        let b = temp_name("frame_0001.ply", "node02", 4242, 7, 99);
        assert_ne!(a, b);
        assert!(is_temporary(&a) && a.contains("node01"));
        assert_eq!(
            temp_name("x", "a/b c.example", 1, 2, 3),
            ".x.a_b_c_example.1.2.3.tmp"
        );
    }

    #[test]
    fn a_taken_temporary_is_left_alone_and_another_name_drawn() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("sub/out.bin");
        let taken = dir.path().join("sub/.out.bin.taken.tmp");
        fs::create_dir_all(taken.parent().unwrap()).unwrap();
        fs::write(&taken, b"another writer's bytes").unwrap();
        let mut names = vec![dir.path().join("sub/.out.bin.free.tmp"), taken.clone()];
        write_named(&target, b"mine", DirSync::Now, || names.pop().unwrap()).unwrap();
        assert_eq!(fs::read(&target).unwrap(), b"mine");
        assert_eq!(fs::read(&taken).unwrap(), b"another writer's bytes");
        assert!(
            !dir.path().join("sub/.out.bin.free.tmp").exists(),
            "renamed"
        );
    }

    #[test]
    fn a_file_created_new_is_whole_or_left_alone() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("k.lock");
        assert!(create_new_with(&p, b"host 1\n").unwrap());
        assert!(!create_new_with(&p, b"host 2\n").unwrap());
        assert_eq!(fs::read(&p).unwrap(), b"host 1\n");
        assert_eq!(
            fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary left"
        );
    }

    #[test]
    fn a_bare_file_name_is_in_the_working_directory() {
        assert_eq!(dir_of(Path::new("bare.toml")), Path::new("."));
        assert_eq!(dir_of(Path::new("a/b.toml")), Path::new("a"));
        assert_eq!(dir_of(Path::new("/b.toml")), Path::new("/"));
    }

    #[test]
    fn a_failed_write_leaves_the_target_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.bin");
        fs::write(&target, b"old").unwrap();
        // The rename fails: the target is a non-empty directory's name.
        let blocked = dir.path().join("blocked");
        fs::create_dir_all(blocked.join("x")).unwrap();
        assert!(write(&blocked, b"new", DirSync::Later).is_err());
        write(&target, b"new", DirSync::Later).unwrap();
        assert_eq!(fs::read(&target).unwrap(), b"new");
        let temps: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| is_temporary(&e.file_name().to_string_lossy()))
            .collect();
        assert!(temps.is_empty(), "{temps:?}");
    }
}
