//! The output directory: each node's files written durably through a sink while the node
//! computes, and its manifest (`.wavedb/<node>.json`: the key and the files). The layout of
//! `.wavedb/` is known here; the scheduler (`exec`) and `stale` go through this module.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::stages::{Artifact, ArtifactSink, StageError};

/// Threads that write a streaming node's files, and how many files may wait for them.
const WRITERS: usize = 8;
const WRITE_QUEUE: usize = 4;

/// Runs `f` with a sink whose files are written by a few writer threads, so the kind keeps
/// computing while files reach the disk (a mesh sequence is mostly fsync time otherwise); the
/// bounded queue keeps memory to a few files. Each file is a fsynced temporary renamed into
/// place; each directory written into is fsynced once at the end, before the caller records
/// the files in the manifest. Returns `f`'s result (or the first write error), the relative
/// paths sent, and the notices.
pub(super) fn write_through_pool<T>(
    dir: &Path,
    node: &str,
    f: impl FnOnce(&dyn ArtifactSink) -> Result<T, String>,
) -> (Result<T, String>, Vec<String>, Vec<String>, Vec<Missing>) {
    let failed: Mutex<Option<String>> = Mutex::new(None);
    let dirs: Mutex<std::collections::BTreeSet<PathBuf>> = Mutex::default();
    let (tx, rx) = std::sync::mpsc::sync_channel::<(PathBuf, Vec<u8>)>(WRITE_QUEUE);
    let rx = Mutex::new(rx);
    let (result, written, notices, missing) = std::thread::scope(|sc| {
        for _ in 0..WRITERS {
            sc.spawn(|| {
                loop {
                    let job = rx.lock().expect("queue").recv();
                    let Ok((path, bytes)) = job else { break };
                    if let Err(e) = write_durable(&path, &bytes) {
                        failed.lock().expect("flag").get_or_insert(e);
                    }
                }
            });
        }
        let sink = FileSink {
            dir,
            node,
            queue: tx,
            failed: &failed,
            dirs: &dirs,
            written: Mutex::new(Vec::new()),
            notices: Mutex::new(Vec::new()),
            missing: Mutex::new(Vec::new()),
        };
        let result = f(&sink);
        let FileSink {
            queue,
            written,
            notices,
            missing,
            ..
        } = sink;
        // Closing the queue lets the writers finish what is queued and stop; the scope joins
        // them.
        drop(queue);
        (
            result,
            written.into_inner().expect("sink"),
            notices.into_inner().expect("sink"),
            missing.into_inner().expect("sink"),
        )
    });
    let mut result = match failed.into_inner().expect("flag") {
        Some(e) => result.and(Err(e)),
        None => result,
    };
    for d in dirs.into_inner().expect("dirs") {
        if let Err(e) = std::fs::File::open(&d).and_then(|f| f.sync_all()) {
            result = result.and(Err(format!("cannot sync {}: {e}", d.display())));
        }
    }
    // Files arrive in the order threads finish them; sorted, the manifest is the same bytes
    // for any thread count.
    let mut written = written;
    written.sort();
    (result, written, notices, missing)
}

/// Writes `bytes` to `path` atomically; the caller fsyncs the directory once for many files.
fn write_durable(path: &Path, bytes: &[u8]) -> Result<(), String> {
    crate::durable::write(path, bytes, crate::durable::DirSync::Later)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Hands each artifact to the writer threads; collects the paths and notices.
struct FileSink<'r> {
    dir: &'r Path,
    node: &'r str,
    queue: std::sync::mpsc::SyncSender<(PathBuf, Vec<u8>)>,
    failed: &'r Mutex<Option<String>>,
    dirs: &'r Mutex<std::collections::BTreeSet<PathBuf>>,
    written: Mutex<Vec<String>>,
    notices: Mutex<Vec<String>>,
    missing: Mutex<Vec<Missing>>,
}

impl ArtifactSink for FileSink<'_> {
    fn write(&self, a: Artifact) -> Result<(), StageError> {
        if let Some(e) = self.failed.lock().expect("flag").clone() {
            return Err(StageError(e));
        }
        let rel = a.path.to_string_lossy().into_owned();
        crate::pipeline::safe_relative_path(&rel)
            .map_err(|e| StageError(format!("refusing to write output {rel}: {e}")))?;
        let path = self.dir.join(&a.path);
        let parent = path.parent().unwrap_or(self.dir).to_path_buf();
        {
            let mut dirs = self.dirs.lock().expect("dirs");
            if !dirs.contains(&parent) {
                std::fs::create_dir_all(&parent)
                    .map_err(|e| StageError(format!("cannot create {}: {e}", parent.display())))?;
                dirs.insert(parent);
            }
        }
        self.queue
            .send((path, a.bytes))
            .map_err(|_| StageError("internal: the file writers stopped".into()))?;
        self.written.lock().expect("sink").push(rel);
        Ok(())
    }
    fn notice(&self, text: String) {
        tracing::warn!(node = %self.node, "{text}");
        self.notices.lock().expect("sink").push(text);
    }
    fn program_missing(&self, program: &str, text: String) {
        self.missing.lock().expect("sink").push(Missing {
            program: program.to_string(),
            notice: text.clone(),
        });
        self.notice(text);
    }
}

/// What the output directory holds for one node: the key and the output digest its files
/// were written for, the files, and the optional programs that were missing then, with their
/// notices.
#[derive(serde::Serialize, serde::Deserialize, Default)]
pub(super) struct Manifest {
    /// The node's id (absent from manifests written before it was recorded).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub(super) node: String,
    /// The name of the pipeline that wrote it (absent from manifests written before it was
    /// recorded).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub(super) pipeline: String,
    pub(super) key: String,
    /// The digest of the output the files were written from. A key names one output for a
    /// correct build, but an output recomputed after its cache entry went can differ (a kind
    /// changed without a version bump), and its files must follow it. Empty in manifests
    /// written before it was recorded, and while a streaming kind is still computing.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub(super) digest: String,
    /// [`crate::stages::Kind::files_version`] of the code that wrote the files.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub(super) files_version: u32,
    /// The files, relative to the output directory.
    pub(super) files: Vec<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub(super) missing: Vec<Missing>,
}

impl Manifest {
    /// Where the manifest of node `id` lives in the output directory `out_dir`.
    pub(super) fn path(out_dir: &Path, id: &str) -> PathBuf {
        out_dir
            .join(MANIFESTS)
            .join(format!("{}.json", super::sanitize(id)))
    }

    /// The paths of every manifest in `out_dir`, sorted.
    pub(super) fn all(out_dir: &Path) -> Vec<PathBuf> {
        let Ok(dir) = std::fs::read_dir(out_dir.join(MANIFESTS)) else {
            return Vec::new();
        };
        let mut paths: Vec<PathBuf> = dir
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "json"))
            .collect();
        paths.sort();
        paths
    }

    /// The manifest at `path`, if it is one.
    pub(super) fn read(path: &Path) -> Option<Manifest> {
        std::fs::read_to_string(path)
            .ok()
            .and_then(|t| serde_json::from_str::<Manifest>(&t).ok())
    }
}

/// Whether the output directory holds a node's files as a run would write them.
pub(super) enum FilesState {
    /// All of them, with the notices of the programs they were written without.
    Current {
        files: Vec<PathBuf>,
        notices: Vec<String>,
    },
    /// They must be written (again), and why.
    Stale(String),
}

/// The state of node `id`'s files in `out_dir` for its `key`, the `digest` of its output
/// (unknown while it computes) and its kind's `files_version`.
pub(super) fn files_state(
    out_dir: &Path,
    id: &str,
    key: &str,
    digest: Option<&str>,
    files_version: u32,
) -> FilesState {
    let stale = |why: &str| FilesState::Stale(why.to_string());
    let Some(m) = Manifest::read(&Manifest::path(out_dir, id)) else {
        return stale("none written yet");
    };
    if m.key.is_empty() {
        return stale("an earlier write did not finish");
    }
    if m.key != key {
        return stale("written for other parameters or inputs");
    }
    if digest.is_some_and(|d| m.digest != d) {
        return stale(if m.digest.is_empty() {
            "written before manifests recorded the output"
        } else {
            "written from another output of this node"
        });
    }
    if m.files_version != files_version {
        return stale("drawn by another version");
    }
    let files: Vec<PathBuf> = m.files.iter().map(|f| out_dir.join(f)).collect();
    let missing = files.iter().filter(|f| !f.is_file()).count();
    if missing > 0 {
        return FilesState::Stale(format!("{missing} of {} missing", files.len()));
    }
    if let Some(p) = m.missing.iter().find(|p| on_path(&p.program)) {
        return FilesState::Stale(format!("`{}` is installed now", p.program));
    }
    FilesState::Current {
        files,
        notices: m.missing.into_iter().map(|p| p.notice).collect(),
    }
}

/// The directory of the output directory that holds the nodes' manifests.
pub(super) const MANIFESTS: &str = ".wavedb";

/// The lock file in [`MANIFESTS`]: `run` holds it shared while it writes, `clean` exclusively.
const LOCK: &str = "lock";

fn is_zero(v: &u32) -> bool {
    *v == 0
}

/// An optional program a node's files were written without, and the notice it gave.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug, PartialEq)]
pub(super) struct Missing {
    pub(super) program: String,
    pub(super) notice: String,
}

/// True when `program` is an existing file in one of the `PATH`'s directories.
pub(super) fn on_path(program: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(program).is_file()))
}

/// Writes artifacts under `dir`, each atomically. Paths must be relative and free of `..`.
pub fn write_artifacts(dir: &Path, arts: &[Artifact]) -> Result<Vec<PathBuf>, String> {
    let mut out = Vec::new();
    for a in arts {
        let s = a.path.to_string_lossy();
        crate::pipeline::safe_relative_path(&s)
            .map_err(|e| format!("refusing to write output {s}: {e}"))?;
        let p = dir.join(&a.path);
        crate::durable::write(&p, &a.bytes, crate::durable::DirSync::Now)
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
        out.push(p);
    }
    Ok(out)
}

/// True when `out_dir` holds wavedb outputs: a run wrote its manifest directory.
pub fn holds_outputs(out_dir: &Path) -> bool {
    out_dir.join(MANIFESTS).is_dir()
}

/// Why the output directory cannot be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another process holds it the other way.
    #[error("another wavedb process is using {0}")]
    Busy(String),
    /// The lock file cannot be opened or locked.
    #[error("cannot lock {0}: {1}")]
    Io(String, std::io::Error),
}

/// Locks `out_dir` (creating its manifest directory): shared, waiting for a `clean` to end,
/// for a run that writes files; exclusive, without waiting, for `clean`. The lock lasts as
/// long as the returned file is open.
pub fn lock(out_dir: &Path, exclusive: bool) -> Result<File, LockError> {
    let dir = out_dir.join(MANIFESTS);
    let path = dir.join(LOCK);
    let io = |e| LockError::Io(path.display().to_string(), e);
    std::fs::create_dir_all(&dir).map_err(io)?;
    let f = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(io)?;
    if exclusive {
        match f.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(LockError::Busy(out_dir.display().to_string()));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io(e)),
        }
    } else {
        f.lock_shared().map_err(io)?;
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::Artifact;

    #[test]
    fn the_files_a_pool_wrote_are_listed_in_order_whatever_order_they_came() {
        let dir = tempfile::tempdir().unwrap();
        let (result, written, _, _) = write_through_pool(dir.path(), "n", |sink| {
            for name in ["c.txt", "a.txt", "sub/b.txt"] {
                sink.write(Artifact::new(name, name.as_bytes()))
                    .map_err(|e| e.to_string())?;
            }
            Ok(())
        });
        result.unwrap();
        assert_eq!(written, ["a.txt", "c.txt", "sub/b.txt"]);
        assert_eq!(
            std::fs::read(dir.path().join("sub/b.txt")).unwrap(),
            b"sub/b.txt"
        );
    }
}
