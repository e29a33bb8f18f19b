//! The content-addressed store under the cache directory.
//!
//! Layout (nothing outside this module knows it):
//! - `blobs/ab/<digest>`: a node output, zstd-compressed; `<digest>` is the blake3 of the
//!   uncompressed MessagePack bytes, so identical outputs are stored once.
//! - `actions/ab/<key>.json`: the action entry of a node key: its output digest and metadata
//!   (node id, parameters, input digests, seconds, sizes, creation time). The file's
//!   modification time is the entry's last use.
//! - `locks/<key>.lock`: held while a process computes that key.
//! - `aux/ab/<key>`: what a kind keeps for reuse across nodes and runs
//!   ([`crate::node::AuxStore`], today the warp registrations of `mesh`): the blake3 of the
//!   raw bytes, then the bytes zstd-compressed. Verified on every read; `cache gc` removes those unused for
//!   [`AUX_UNUSED`].
//! - `quarantine/<time>-<host>-<pid>/`: damaged files moved aside by the process named, under
//!   their paths in the store, with `why.txt` saying what was wrong with each; nothing reads
//!   them, and `cache gc` removes them.
//!
//! Invariants: a blob is complete before any action entry names it (blob written and renamed
//! first, then the entry); every file appears by an atomic rename of a fsynced temporary file
//! in the same directory, followed by a fsync of the directory, so `kill -9` at any moment
//! leaves no entry pointing at a missing or partial blob. Every read verifies the digest, and a
//! hit checks that its blob exists with the size recorded in the entry; a damaged file is
//! moved to the quarantine and reported, never returned, so the next run recomputes it. There
//! is no global lock: writers on several hosts only ever rename complete files into place.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

/// Errors of the store itself (I/O); damaged entries are not errors but misses.
#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    /// The cache directory cannot be created or written.
    #[error(
        "cache directory {path}: {source}; pass a writable directory with --cache-dir or WAVEDB_CACHE"
    )]
    Unusable {
        /// The directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A read-only command was pointed at a directory that does not exist.
    #[error(
        "no cache directory {path}: nothing has been stored there; run a pipeline first, or pass \
         the cache's directory with --cache-dir or WAVEDB_CACHE"
    )]
    Missing {
        /// The directory.
        path: PathBuf,
    },
    /// The cache is read-only (a shared copy mounted so, or files without write permission):
    /// it serves what it holds, but cannot store what must be computed.
    #[error(
        "cache {path} is read-only: it serves the outputs it holds but cannot store new ones; \
         pass --cache-dir (or WAVEDB_CACHE) a writable directory to compute them"
    )]
    ReadOnly {
        /// The cache directory.
        path: PathBuf,
    },
    /// An I/O error on one file.
    #[error("cache file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CacheError + '_ {
    move |source| CacheError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// What the store records for one node key.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionEntry {
    /// The node key (hex).
    pub key: String,
    /// Digest of the output (hex).
    pub digest: String,
    /// False for ephemeral outputs: the digest is recorded, the blob is not kept.
    pub stored: bool,
    /// Node id, e.g. `simulate[column_height=0.35]`.
    pub node: String,
    /// Stage name.
    pub stage: String,
    /// Stage kind and its version.
    pub kind: String,
    /// Version of the kind's code.
    pub kind_version: u32,
    /// Engine version that wrote the entry.
    pub engine: String,
    /// The node's canonical parameters.
    pub params: serde_json::Value,
    /// Output digests of the inputs, per port.
    pub inputs: Vec<Vec<String>>,
    /// Compute time in seconds.
    pub seconds: f64,
    /// Serialized output size.
    pub raw_bytes: u64,
    /// Compressed size on disk (0 when not stored).
    pub stored_bytes: u64,
    /// Creation time, seconds since the Unix epoch.
    pub created: u64,
}

/// The store. Cheap to clone.
#[derive(Debug, Clone)]
pub struct Store {
    root: PathBuf,
    /// Opened by [`Store::read_only`], or found not writable by [`Store::open`]: lookups move
    /// nothing, and storing is refused with [`CacheError::ReadOnly`].
    read_only: bool,
}

/// Whole-store figures for `wavedb cache stats`.
#[derive(Debug, Default, Clone, Serialize)]
pub struct Stats {
    /// Action entries.
    pub entries: usize,
    /// Distinct blobs on disk.
    pub blobs: usize,
    /// Sum of raw (uncompressed) sizes of the blobs.
    pub raw_bytes: u64,
    /// Bytes of the blobs on disk.
    pub stored_bytes: u64,
    /// Per stage kind: entries, raw bytes, stored bytes.
    pub per_kind: BTreeMap<String, (usize, u64, u64)>,
    /// Auxiliary files (`aux/`: work kinds keep for reuse, such as warp registrations).
    pub aux_files: usize,
    /// Bytes of the auxiliary files on disk.
    pub aux_bytes: u64,
}

/// What `wavedb cache gc` removed.
#[derive(Debug, Default, Clone, PartialEq, Serialize)]
pub struct GcReport {
    /// Action entries.
    pub entries: usize,
    /// Blobs no entry named.
    pub blobs: usize,
    /// Temporaries left by crashed writers.
    pub temporaries: usize,
    /// Auxiliary files unused for [`AUX_UNUSED`].
    pub aux: usize,
    /// Bytes of those blobs and temporaries.
    pub bytes: u64,
    /// Bytes of the quarantine, emptied.
    pub quarantined_bytes: u64,
}

/// Findings of `wavedb cache verify`.
#[derive(Debug, Default, Clone, Serialize)]
pub struct VerifyReport {
    /// Blobs read and checked.
    pub blobs_checked: usize,
    /// Entries read and checked.
    pub entries_checked: usize,
    /// Auxiliary files read and checked.
    pub aux_checked: usize,
    /// What is damaged, one line each.
    pub problems: Vec<String>,
    /// Where the damaged files were moved (empty when nothing was, or the store is read-only).
    pub quarantine: Option<PathBuf>,
}

const ZSTD_LEVEL: i32 = 3;

impl Store {
    /// Opens (creating if needed) the store at `root` and checks that it is writable. On
    /// failure it removes the directories it created.
    pub fn open(root: &Path) -> Result<Store, CacheError> {
        Self::open_tracked(root).map(|(store, _)| store)
    }

    /// [`Store::open`], also returning the directories it created (outermost first), so that
    /// a caller refusing later can remove them with [`remove_created`].
    pub fn open_tracked(root: &Path) -> Result<(Store, Vec<PathBuf>), CacheError> {
        let mut created = Vec::new();
        let mut open = || -> std::io::Result<()> {
            for sub in ["blobs", "actions", "locks"] {
                created.extend(create_dirs(&root.join(sub))?);
            }
            let probe = root
                .join("locks")
                .join(format!(".probe-{}", std::process::id()));
            fs::write(&probe, b"")?;
            let _ = fs::remove_file(&probe);
            Ok(())
        };
        match open() {
            Ok(()) => Ok((
                Store {
                    root: root.to_path_buf(),
                    read_only: false,
                },
                created,
            )),
            Err(source)
                if created.is_empty()
                    && matches!(
                        source.kind(),
                        std::io::ErrorKind::PermissionDenied
                            | std::io::ErrorKind::ReadOnlyFilesystem
                    )
                    && root.join("actions").is_dir() =>
            {
                tracing::warn!(
                    "cache {} is read-only ({source}): serving what it holds; a node that must \
                     be computed fails",
                    root.display()
                );
                Ok((Store::read_only(root), created))
            }
            Err(source) => {
                remove_created(&created);
                Err(CacheError::Unusable {
                    path: root.to_path_buf(),
                    source,
                })
            }
        }
    }

    /// Opens an existing store without creating anything (for read-only commands). A
    /// directory that holds no store yet is an empty store; one that does not exist is
    /// [`CacheError::Missing`].
    pub fn open_existing(root: &Path) -> Result<Store, CacheError> {
        if !root.is_dir() {
            return Err(CacheError::Missing {
                path: root.to_path_buf(),
            });
        }
        Ok(Store {
            root: root.to_path_buf(),
            read_only: false,
        })
    }

    /// The store at `root` for lookups only: creates, changes and removes nothing, and finds
    /// nothing where there is no store (for `plan` and `explain`, which must not write).
    pub fn read_only(root: &Path) -> Store {
        Store {
            root: root.to_path_buf(),
            read_only: true,
        }
    }

    /// The cache directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn blob_path(&self, digest: &str) -> PathBuf {
        self.root.join("blobs").join(&digest[..2]).join(digest)
    }

    fn aux_path(&self, key: &str) -> PathBuf {
        self.root.join("aux").join(&key[..2]).join(key)
    }

    /// The bytes stored under the auxiliary `key` (hex), verified, and marked as used now. A
    /// damaged file is moved to the quarantine and reported as absent.
    pub fn aux_get(&self, key: &str) -> Option<Vec<u8>> {
        let path = self.aux_path(key);
        let bytes = fs::read(&path).ok()?;
        match aux_raw(&bytes) {
            Some(raw) => {
                if !self.read_only {
                    let _ = mark_now(&path);
                }
                Some(raw)
            }
            None => {
                self.quarantine(&path, "auxiliary file whose digest does not match");
                None
            }
        }
    }

    /// Stores `raw` under the auxiliary `key` (hex), atomically.
    pub fn aux_put(&self, key: &str, raw: &[u8]) -> Result<(), CacheError> {
        if self.read_only {
            return Err(CacheError::ReadOnly {
                path: self.root.clone(),
            });
        }
        let path = self.aux_path(key);
        let mut bytes = blake3::hash(raw).as_bytes().to_vec();
        bytes.extend(zstd::encode_all(raw, ZSTD_LEVEL).map_err(io_err(&path))?);
        // Whole or absent like every file here, but not synced: a file a crash loses is
        // computed again, and one it damages fails its digest.
        crate::durable::write(&path, &bytes, crate::durable::DirSync::Never).map_err(io_err(&path))
    }

    fn action_path(&self, key: &str) -> PathBuf {
        self.root
            .join("actions")
            .join(&key[..2])
            .join(format!("{key}.json"))
    }

    /// The action entry for `key`, if present and readable. An unreadable entry (a foreign or
    /// damaged file) is treated as absent, and reported and removed unless the store is
    /// read-only.
    pub fn lookup(&self, key: &str) -> Option<ActionEntry> {
        let path = self.action_path(key);
        let bytes = fs::read(&path).ok()?;
        match serde_json::from_slice::<ActionEntry>(&bytes) {
            Ok(e) if e.key == key => Some(e),
            _ if self.read_only => None,
            _ => {
                self.quarantine(&path, "unreadable entry, or one naming another key");
                None
            }
        }
    }

    /// The action entry for `key` when its output can be had: the blob is present with the
    /// size the entry recorded, or the entry is ephemeral (recomputed on demand). One `stat`,
    /// no read: a truncated or missing blob is caught here, damage of the same size when the
    /// blob is read ([`Store::read_blob`]) or verified.
    pub fn lookup_usable(&self, key: &str) -> Option<ActionEntry> {
        let e = self.lookup(key)?;
        if self.holds_output(&e) {
            return Some(e);
        }
        let path = self.blob_path(&e.digest);
        if let Ok(m) = fs::metadata(&path)
            && m.is_file()
        {
            let why = format!(
                "{} bytes where entry {key} recorded {}",
                m.len(),
                e.stored_bytes
            );
            self.quarantine(&path, &why);
        }
        None
    }

    /// Marks an entry as used now (its file's modification time), for least-recently-used gc.
    pub fn touch(&self, key: &str) {
        let _ = mark_now(&self.action_path(key));
    }

    /// True when the blob file exists (not verified).
    pub fn has_blob(&self, digest: &str) -> bool {
        self.blob_path(digest).is_file()
    }

    /// True when `e`'s output can be had: it is ephemeral, or its blob exists with the size
    /// the entry records (one `stat`, nothing moved; see [`Store::lookup_usable`]).
    pub fn holds_output(&self, e: &ActionEntry) -> bool {
        !e.stored
            || fs::metadata(self.blob_path(&e.digest))
                .is_ok_and(|m| m.is_file() && (e.stored_bytes == 0 || m.len() == e.stored_bytes))
    }

    /// Reads and verifies a blob. A blob that fails to decompress or whose digest differs is
    /// reported, removed and returned as `None`, so the caller recomputes it.
    pub fn read_blob(&self, digest: &str) -> Option<Vec<u8>> {
        let path = self.blob_path(digest);
        let compressed = fs::read(&path).ok()?;
        let raw = decode_verified(&compressed, digest);
        if raw.is_none() {
            self.quarantine(&path, "digest mismatch or truncated");
        }
        raw
    }

    /// Stores `raw` (when given) and then the entry, recording the blob's size on disk in
    /// `entry.stored_bytes`. A blob already present with that size is kept (it was refreshed so
    /// that a concurrent `gc` spares it until the entry names it); one of another size is
    /// replaced.
    pub fn put(&self, entry: &mut ActionEntry, raw: Option<&[u8]>) -> Result<(), CacheError> {
        if self.read_only {
            // An output recomputed because it is not kept (ephemeral) is already recorded.
            return match self.lookup(&entry.key) {
                Some(e) if e.digest == entry.digest && self.holds_output(&e) => Ok(()),
                _ => Err(CacheError::ReadOnly {
                    path: self.root.clone(),
                }),
            };
        }
        if let Some(raw) = raw {
            let path = self.blob_path(&entry.digest);
            let compressed = zstd::encode_all(raw, ZSTD_LEVEL).map_err(io_err(&path))?;
            entry.stored_bytes = compressed.len() as u64;
            let present = fs::metadata(&path)
                .is_ok_and(|m| m.is_file() && m.len() == entry.stored_bytes)
                && mark_now(&path).is_ok();
            if !present {
                write_atomic(&path, &compressed)?;
            }
        }
        let path = self.action_path(&entry.key);
        let json = serde_json::to_vec_pretty(entry).expect("action entries serialize");
        write_atomic(&path, &json)
    }

    /// Moves a damaged file of the store to this process's quarantine directory and says so;
    /// a read-only store leaves it. A file another process moved meanwhile is no matter.
    fn quarantine(&self, path: &Path, why: &str) -> Option<PathBuf> {
        self.move_aside(path, why, true)
    }

    /// [`Store::quarantine`]; `verify`, which lists what it moved itself, says nothing here.
    fn move_aside(&self, path: &Path, why: &str, tell: bool) -> Option<PathBuf> {
        if self.read_only {
            return None;
        }
        let rel = path.strip_prefix(&self.root).ok()?;
        let dir = self.root.join(QUARANTINE).join(quarantine_stamp());
        let dest = dir.join(rel);
        let moved = dest
            .parent()
            .map_or(Ok(()), fs::create_dir_all)
            .and_then(|()| fs::rename(path, &dest));
        match moved {
            Ok(()) => {
                if let Ok(mut f) = fs::File::options()
                    .create(true)
                    .append(true)
                    .open(dir.join("why.txt"))
                {
                    let _ = writeln!(f, "{}: {why}", rel.display());
                }
                if tell {
                    tracing::warn!(
                        "damaged cache file {} ({why}) moved to {}; what it held is recomputed",
                        path.display(),
                        dest.display()
                    );
                }
                Some(dir)
            }
            Err(_) if !path.exists() => None,
            Err(e) => {
                tracing::warn!(
                    "damaged cache file {} ({why}) cannot be moved aside: {e}",
                    path.display()
                );
                None
            }
        }
    }

    /// Every readable action entry, in key order.
    pub fn entries(&self) -> Vec<ActionEntry> {
        let mut out = Vec::new();
        for path in files_under(&self.root.join("actions")) {
            if path.extension().is_some_and(|e| e == "json")
                && let Ok(bytes) = fs::read(&path)
                && let Ok(e) = serde_json::from_slice::<ActionEntry>(&bytes)
            {
                out.push(e);
            }
        }
        out.sort_by(|a, b| a.key.cmp(&b.key));
        out
    }

    /// Store figures.
    pub fn stats(&self) -> Stats {
        let mut s = Stats::default();
        let mut seen = BTreeSet::new();
        for e in self.entries() {
            s.entries += 1;
            let k = s.per_kind.entry(e.kind.clone()).or_default();
            k.0 += 1;
            if e.stored && seen.insert(e.digest.clone()) && self.has_blob(&e.digest) {
                k.1 += e.raw_bytes;
                k.2 += e.stored_bytes;
                s.raw_bytes += e.raw_bytes;
            }
        }
        for path in files_under(&self.root.join("blobs")) {
            s.blobs += 1;
            s.stored_bytes += fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        }
        for path in files_under(&self.root.join("aux")) {
            s.aux_files += 1;
            s.aux_bytes += fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        }
        s
    }

    /// Reads every blob and entry and checks digests, sizes and references. What is damaged
    /// (a blob that fails its digest; an entry that is unreadable, names another key, or
    /// points at a blob that is missing, damaged or of another size) is reported and moved to
    /// the quarantine, so that the next run recomputes it and `verify` then passes.
    pub fn verify(&self) -> VerifyReport {
        let mut r = VerifyReport::default();
        let mut good = BTreeMap::new();
        let note = |r: &mut VerifyReport, path: &Path, problem: String, why: &str| {
            r.problems.push(problem);
            if let Some(q) = self.move_aside(path, why, false) {
                r.quarantine = Some(q);
            }
        };
        for path in files_under(&self.root.join("blobs")) {
            let name = path
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("")
                .to_string();
            if name.starts_with('.') {
                continue; // a temporary file of a writer still at work, or left by a crash
            }
            r.blobs_checked += 1;
            match blob_size_if_sound(&path, &name) {
                Some(len) => {
                    good.insert(name, len);
                }
                None => note(
                    &mut r,
                    &path,
                    format!(
                        "blob {} is damaged (digest mismatch or truncated)",
                        path.display()
                    ),
                    "digest mismatch or truncated",
                ),
            }
        }
        for path in files_under(&self.root.join("actions")) {
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.starts_with('.') {
                continue;
            }
            r.entries_checked += 1;
            let entry = fs::read(&path)
                .ok()
                .and_then(|b| serde_json::from_slice::<ActionEntry>(&b).ok());
            let problem = match entry {
                None => Some(format!("entry {} is unreadable", path.display())),
                Some(e) if format!("{}.json", e.key) != name => {
                    Some(format!("entry {} names key {}", path.display(), e.key))
                }
                Some(e) if e.stored => {
                    // A blob stored after the scan above (a run at work) is checked now.
                    let len = good
                        .get(&e.digest)
                        .copied()
                        .or_else(|| blob_size_if_sound(&self.blob_path(&e.digest), &e.digest));
                    match len {
                        None => Some(format!(
                            "entry {} ({}) points at blob {} which is missing or damaged",
                            path.display(),
                            e.node,
                            e.digest
                        )),
                        Some(len) if e.stored_bytes != 0 && len != e.stored_bytes => Some(format!(
                            "entry {} ({}) records {} bytes for blob {} of {len}",
                            path.display(),
                            e.node,
                            e.stored_bytes,
                            e.digest
                        )),
                        Some(_) => None,
                    }
                }
                Some(_) => None,
            };
            if let Some(p) = problem {
                note(&mut r, &path, p, "damaged entry, or one whose blob is");
            }
        }
        for path in files_under(&self.root.join("aux")) {
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.starts_with('.') {
                continue;
            }
            r.aux_checked += 1;
            if fs::read(&path).ok().and_then(|b| aux_raw(&b)).is_none() {
                let p = format!("auxiliary file {} is damaged", path.display());
                note(
                    &mut r,
                    &path,
                    p,
                    "auxiliary file whose digest does not match",
                );
            }
        }
        r
    }

    /// Removes entries not in `keep` (when given) and then least recently used entries until
    /// the blobs fit `max_bytes` (when given); then blobs no entry names and temporaries left
    /// by crashes, both only once older than [`GC_GRACE`] (a run at work writes its blob a
    /// moment before the entry that names it); then the quarantine.
    pub fn gc(&self, keep: Option<&BTreeSet<String>>, max_bytes: Option<u64>) -> GcReport {
        let mut entries: Vec<(SystemTime, ActionEntry)> = self
            .entries()
            .into_iter()
            .map(|e| {
                let t = fs::metadata(self.action_path(&e.key))
                    .and_then(|m| m.modified())
                    .unwrap_or(UNIX_EPOCH);
                (t, e)
            })
            .collect();
        let mut r = GcReport::default();
        if let Some(keep) = keep {
            entries.retain(|(_, e)| {
                let k = keep.contains(&e.key);
                if !k && fs::remove_file(self.action_path(&e.key)).is_ok() {
                    r.entries += 1;
                }
                k
            });
        }
        if let Some(max) = max_bytes {
            entries.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.key.cmp(&b.1.key))); // newest first
            let mut total = 0u64;
            let mut counted = BTreeSet::new();
            entries.retain(|(_, e)| {
                if e.stored && counted.insert(e.digest.clone()) {
                    total += e.stored_bytes;
                }
                let k = total <= max;
                if !k && fs::remove_file(self.action_path(&e.key)).is_ok() {
                    r.entries += 1;
                }
                k
            });
        }
        let live: BTreeSet<String> = entries.iter().map(|(_, e)| e.digest.clone()).collect();
        let older = |m: &fs::Metadata, than: Duration| {
            m.modified()
                .ok()
                .and_then(|t| SystemTime::now().duration_since(t).ok())
                .is_some_and(|age| age > than)
        };
        let old = |m: &fs::Metadata| older(m, GC_GRACE);
        for sub in ["blobs", "actions", "locks"] {
            for path in files_under(&self.root.join(sub)) {
                let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
                let temporary = crate::durable::is_temporary(name);
                let orphan = sub == "blobs" && !name.starts_with('.') && !live.contains(name);
                let Ok(meta) = fs::metadata(&path) else {
                    continue;
                };
                if (temporary || orphan) && old(&meta) && fs::remove_file(&path).is_ok() {
                    if orphan {
                        r.blobs += 1;
                    } else {
                        r.temporaries += 1;
                    }
                    r.bytes += meta.len();
                }
            }
        }
        for path in files_under(&self.root.join("aux")) {
            let Ok(meta) = fs::metadata(&path) else {
                continue;
            };
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            let stale =
                older(&meta, AUX_UNUSED) || (crate::durable::is_temporary(name) && old(&meta));
            if stale && fs::remove_file(&path).is_ok() {
                r.aux += 1;
                r.bytes += meta.len();
            }
        }
        let q = self.root.join(QUARANTINE);
        for path in files_under(&q) {
            r.quarantined_bytes += fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        }
        if q.exists() && fs::remove_dir_all(&q).is_err() {
            r.quarantined_bytes = 0;
        }
        r
    }

    /// Tries to take the per-key lock. `Ok(Some(guard))` when taken, `Ok(None)` when another
    /// live process holds it. A lock whose holder stopped beating for [`STALE_AFTER`] (or whose
    /// process on this host is gone) is broken. File systems whose `O_EXCL` does not work
    /// across hosts can at worst let two hosts compute the same key: harmless, since outputs are
    /// deterministic and stored by atomic rename.
    pub fn try_lock(&self, key: &str) -> Result<Option<LockGuard>, CacheError> {
        if self.read_only {
            return Err(CacheError::ReadOnly {
                path: self.root.clone(),
            });
        }
        let path = self.root.join("locks").join(format!("{key}.lock"));
        let host = crate::durable::hostname();
        let me = format!("{host} {}\n", std::process::id());
        // Created with its holder written in, so a holder killed at any moment leaves a lock
        // that names its process and is broken at once.
        match crate::durable::create_new_with(&path, me.as_bytes()) {
            Ok(true) => Ok(Some(LockGuard::new(path))),
            Ok(false) => {
                if lock_is_stale(&path, host) {
                    tracing::warn!("breaking stale lock {}", path.display());
                    let _ = fs::remove_file(&path);
                }
                Ok(None)
            }
            Err(e) => Err(CacheError::Io { path, source: e }),
        }
    }
}

/// How old a blob no entry names, or a temporary, must be before `gc` removes it.
pub const GC_GRACE: Duration = Duration::from_secs(600);

/// `cache gc` removes auxiliary files ([`Store::aux_get`]) not read for this long.
pub const AUX_UNUSED: Duration = Duration::from_secs(7 * 24 * 3600);

/// A lock whose holder has not refreshed it for this long is considered abandoned.
pub const STALE_AFTER: Duration = Duration::from_secs(30);
const HEARTBEAT: Duration = Duration::from_secs(3);

fn lock_is_stale(path: &Path, host: &str) -> bool {
    let Ok(meta) = fs::metadata(path) else {
        return false;
    };
    if let Ok(text) = fs::read_to_string(path) {
        let mut parts = text.split_whitespace();
        if let (Some(h), Some(pid)) = (parts.next(), parts.next())
            && h == host
            && cfg!(target_os = "linux")
            && !Path::new("/proc").join(pid).exists()
        {
            return true;
        }
    }
    meta.modified()
        .ok()
        .and_then(|m| SystemTime::now().duration_since(m).ok())
        .is_some_and(|age| age > STALE_AFTER)
}

/// Holds a per-key lock; refreshes it from a heartbeat thread and removes it on drop.
#[derive(Debug)]
pub struct LockGuard {
    path: PathBuf,
    /// Dropped to stop the heartbeat: the thread wakes at once instead of at its next beat,
    /// so releasing a lock costs no sleep.
    stop: Option<std::sync::mpsc::Sender<()>>,
    beat: Option<std::thread::JoinHandle<()>>,
}

impl LockGuard {
    fn new(path: PathBuf) -> LockGuard {
        let (stop, stopped) = std::sync::mpsc::channel::<()>();
        let p = path.clone();
        let beat = std::thread::spawn(move || {
            while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) =
                stopped.recv_timeout(HEARTBEAT)
            {
                let _ = mark_now(&p);
            }
        });
        LockGuard {
            path,
            stop: Some(stop),
            beat: Some(beat),
        }
    }
}

impl Drop for LockGuard {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(b) = self.beat.take() {
            let _ = b.join();
        }
        let _ = fs::remove_file(&self.path);
    }
}

/// Writes `bytes` to `path` atomically ([`crate::durable::write`], the directory fsynced).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CacheError> {
    crate::durable::write(path, bytes, crate::durable::DirSync::Now).map_err(io_err(path))
}

/// Creates `dir` and its missing ancestors; returns the directories it created, outermost
/// first (on failure it removes those it had created).
pub fn create_dirs(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let missing: Vec<PathBuf> = dir
        .ancestors()
        .take_while(|a| !a.as_os_str().is_empty() && fs::symlink_metadata(a).is_err())
        .map(Path::to_path_buf)
        .collect();
    let mut created = Vec::new();
    for d in missing.into_iter().rev() {
        if let Err(e) = fs::create_dir(&d) {
            if e.kind() == std::io::ErrorKind::AlreadyExists && d.is_dir() {
                continue; // made meanwhile by another process: not ours to remove
            }
            remove_created(&created);
            return Err(e);
        }
        created.push(d);
    }
    if !dir.is_dir() {
        remove_created(&created);
        return Err(std::io::Error::new(
            std::io::ErrorKind::NotADirectory,
            "not a directory",
        ));
    }
    Ok(created)
}

/// Removes directories [`create_dirs`] created, innermost first, where they are still empty.
pub fn remove_created(dirs: &[PathBuf]) {
    for d in dirs.iter().rev() {
        let _ = fs::remove_dir(d);
    }
}

/// The size on disk of the blob at `path` when it decompresses to bytes whose blake3 is
/// `digest`.
fn blob_size_if_sound(path: &Path, digest: &str) -> Option<u64> {
    let c = fs::read(path).ok()?;
    decode_verified(&c, digest).map(|_| c.len() as u64)
}

/// The uncompressed bytes of a blob when they decompress and their blake3 is `digest`.
/// The raw bytes of an auxiliary file (the blake3 of the raw bytes, then the bytes
/// zstd-compressed), when they match their digest.
fn aux_raw(file: &[u8]) -> Option<Vec<u8>> {
    let (digest, compressed) = file.split_at_checked(32)?;
    zstd::decode_all(compressed)
        .ok()
        .filter(|raw| blake3::hash(raw).as_bytes()[..] == *digest)
}

fn decode_verified(compressed: &[u8], digest: &str) -> Option<Vec<u8>> {
    zstd::decode_all(compressed)
        .ok()
        .filter(|raw| blake3::hash(raw).to_hex().as_str() == digest)
}

/// Sets a file's modification time to now: an entry's last use, a present blob's refresh, a
/// lock's heartbeat.
fn mark_now(path: &Path) -> std::io::Result<()> {
    fs::File::options()
        .append(true)
        .open(path)?
        .set_modified(SystemTime::now())
}

/// The store's quarantine directory.
const QUARANTINE: &str = "quarantine";

/// This process's directory name in the quarantine: time, host, process.
fn quarantine_stamp() -> &'static str {
    static STAMP: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    STAMP.get_or_init(|| {
        format!(
            "{}-{}-{}",
            now_secs(),
            crate::durable::file_safe(crate::durable::hostname()),
            std::process::id()
        )
    })
}

fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = fs::read_dir(&d) else { continue };
        for ent in rd.flatten() {
            let p = ent.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// Seconds since the Unix epoch.
pub fn now_secs() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

impl crate::node::AuxStore for Store {
    fn get(&self, key: &[u8; 32]) -> Option<Vec<u8>> {
        self.aux_get(blake3::Hash::from(*key).to_hex().as_str())
    }
    fn put(&self, key: &[u8; 32], raw: &[u8]) {
        if let Err(e) = self.aux_put(blake3::Hash::from(*key).to_hex().as_str(), raw) {
            tracing::debug!("auxiliary output not kept: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};

    #[test]
    fn auxiliary_files_are_verified_quarantined_when_damaged_and_dropped_unused() {
        use crate::node::AuxStore;
        let tmp = tempfile::tempdir().unwrap();
        let store = Store::open(tmp.path()).unwrap();
        let (k1, k2) = ([1u8; 32], [2u8; 32]);
        assert_eq!(AuxStore::get(&store, &k1), None);
        AuxStore::put(&store, &k1, b"a flow");
        AuxStore::put(&store, &k2, b"another");
        assert_eq!(AuxStore::get(&store, &k1).as_deref(), Some(&b"a flow"[..]));
        let r = store.verify();
        assert_eq!((r.aux_checked, r.problems.len()), (2, 0));
        let on_disk: u64 = files_under(&tmp.path().join("aux"))
            .iter()
            .map(|p| fs::metadata(p).unwrap().len())
            .sum();
        let stats = store.stats();
        assert_eq!((stats.aux_files, stats.aux_bytes), (2, on_disk));
        assert!(on_disk > 2 * 32, "each file holds a digest and the bytes");
        // One byte of the compressed part changed: not returned, moved aside.
        let path = store.aux_path(blake3::Hash::from(k2).to_hex().as_str());
        let mut bytes = fs::read(&path).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x40;
        fs::write(&path, &bytes).unwrap();
        assert_eq!(AuxStore::get(&store, &k2), None);
        assert!(!path.exists());
        // A damaged one found by verify is reported and moved aside too.
        AuxStore::put(&store, &k2, b"another");
        fs::write(&path, b"short").unwrap();
        let r = store.verify();
        assert_eq!(r.problems.len(), 1, "{:?}", r.problems);
        assert!(!path.exists());
        // gc keeps what was used lately and drops what was not used for AUX_UNUSED.
        let old = SystemTime::now() - AUX_UNUSED - Duration::from_secs(60);
        let p1 = store.aux_path(blake3::Hash::from(k1).to_hex().as_str());
        AuxStore::put(&store, &k2, b"another");
        fs::File::options()
            .append(true)
            .open(&p1)
            .unwrap()
            .set_modified(old)
            .unwrap();
        let r = store.gc(None, None);
        assert_eq!(r.aux, 1);
        assert!(!p1.exists() && path.exists());
        // A read-only store serves what it holds and keeps nothing new.
        let ro = Store::read_only(tmp.path());
        assert_eq!(AuxStore::get(&ro, &k2).as_deref(), Some(&b"another"[..]));
        AuxStore::put(&ro, &k1, b"x");
        assert_eq!(AuxStore::get(&ro, &k1), None);
    }

    #[test]
    fn create_dirs_reports_what_it_made_and_undoes_only_that() {
        let tmp = tempfile::tempdir().unwrap();
        let a = tmp.path().join("a");
        let made = create_dirs(&a.join("b/c")).unwrap();
        assert_eq!(made, vec![a.clone(), a.join("b"), a.join("b/c")]);
        assert!(create_dirs(&a.join("b")).unwrap().is_empty(), "it existed");
        // A file of someone else's inside keeps the directory holding it.
        fs::write(a.join("keep"), b"x").unwrap();
        remove_created(&made);
        assert!(a.join("keep").is_file() && !a.join("b").exists());
        // In the way: a file where a directory should be. Nothing is made.
        assert!(create_dirs(&a.join("keep/d/e")).is_err());
        assert!(
            create_dirs(&a.join("keep")).is_err(),
            "a file is not a directory"
        );
        assert_eq!(fs::read_dir(&a).unwrap().count(), 1);
    }

    #[test]
    fn a_failed_open_removes_the_directories_it_made() {
        let tmp = tempfile::tempdir().unwrap();
        // `locks` cannot be made where a file stands: `blobs` and `actions` go again.
        let root = tmp.path().join("store");
        fs::create_dir(&root).unwrap();
        fs::write(root.join("locks"), b"x").unwrap();
        assert!(matches!(
            Store::open(&root),
            Err(CacheError::Unusable { .. })
        ));
        let left: Vec<_> = fs::read_dir(&root)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, vec![std::ffi::OsString::from("locks")]);
        assert!(matches!(
            Store::open_existing(&tmp.path().join("none")),
            Err(CacheError::Missing { .. })
        ));
        assert!(
            Store::open_existing(&root).is_ok(),
            "a directory is a store, maybe empty"
        );
    }

    fn entry(key: &str, raw: &[u8]) -> ActionEntry {
        ActionEntry {
            key: key.into(),
            digest: blake3::hash(raw).to_hex().to_string(),
            stored: true,
            node: "n".into(),
            stage: "s".into(),
            kind: "k".into(),
            kind_version: 1,
            engine: "t".into(),
            params: serde_json::Value::Null,
            inputs: vec![],
            seconds: 0.0,
            raw_bytes: raw.len() as u64,
            stored_bytes: 0,
            created: 0,
        }
    }

    #[test]
    fn put_then_read_verifies_and_damage_is_quarantined() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        let raw = vec![7u8; 10_000];
        let mut e = entry(&"ab".repeat(32), &raw);
        s.put(&mut e, Some(&raw)).unwrap();
        assert!(e.stored_bytes > 0 && e.stored_bytes < 1000);
        assert_eq!(s.lookup(&e.key).unwrap(), e);
        assert_eq!(s.read_blob(&e.digest).unwrap(), raw);
        assert!(s.verify().problems.is_empty());
        // Flip a byte: the size still matches, so a hit cannot tell; a read refuses it.
        let p = s.blob_path(&e.digest);
        let mut bytes = fs::read(&p).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0xff;
        fs::write(&p, &bytes).unwrap();
        assert!(s.lookup_usable(&e.key).is_some());
        assert!(s.read_blob(&e.digest).is_none());
        assert!(!p.exists(), "moved aside");
        // Verify finds the entry whose blob is gone and moves it aside too: then the key is a
        // miss, and once the output is stored again the store verifies clean.
        let v = s.verify();
        assert_eq!(v.problems.len(), 1, "{:?}", v.problems);
        let q = v.quarantine.expect("moved");
        assert!(q.join("actions").is_dir() && q.join("blobs").is_dir());
        let why = fs::read_to_string(q.join("why.txt")).unwrap();
        assert_eq!(why.lines().count(), 2, "{why}");
        assert!(s.lookup(&e.key).is_none());
        assert!(s.verify().problems.is_empty());
        s.put(&mut e, Some(&raw)).unwrap();
        assert_eq!(s.read_blob(&e.digest).unwrap(), raw);
        let r = s.gc(None, None);
        assert!(r.quarantined_bytes > 0 && !dir.path().join(QUARANTINE).exists());
        assert!(s.verify().problems.is_empty());
    }

    #[test]
    fn a_truncated_blob_is_a_miss_and_is_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        let raw: Vec<u8> = (0..50_000u32).map(|i| (i * 7 % 251) as u8).collect();
        let mut e = entry(&"ac".repeat(32), &raw);
        s.put(&mut e, Some(&raw)).unwrap();
        let p = s.blob_path(&e.digest);
        let bytes = fs::read(&p).unwrap();
        fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        // A read-only store reports the miss and leaves the file.
        assert!(Store::read_only(dir.path()).lookup_usable(&e.key).is_none());
        assert!(p.exists());
        // The hit check sees the size, without reading.
        assert!(s.lookup_usable(&e.key).is_none());
        assert!(!p.exists());
        // A put over a blob of the wrong size replaces it.
        fs::write(&p, &bytes[..10]).unwrap();
        s.put(&mut e, Some(&raw)).unwrap();
        assert_eq!(fs::read(&p).unwrap(), bytes);
        assert!(s.lookup_usable(&e.key).is_some());
        assert!(s.verify().problems.is_empty());
    }

    #[test]
    fn every_damage_to_an_entry_is_found_and_moved_aside() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        let raw = vec![3u8; 5000];
        type Damage = fn(&str) -> String;
        let damages: [(&str, Damage); 5] = [
            ("truncated", |t| t[..t.len() / 2].to_string()),
            ("not JSON", |_| "\u{0}\u{1}garbage".to_string()),
            ("another key", |t| {
                t.replacen("\"key\": \"", "\"key\": \"0", 1)
            }),
            ("missing blob", |t| {
                let d = blake3::hash(b"nothing stored").to_hex().to_string();
                let start = t.find("\"digest\": \"").unwrap() + 11;
                format!("{}{d}{}", &t[..start], &t[start + 64..])
            }),
            ("wrong size", |t| {
                t.replacen("\"stored_bytes\": ", "\"stored_bytes\": 1", 1)
            }),
        ];
        for (what, damage) in damages {
            let mut e = entry(&"ad".repeat(32), &raw);
            s.put(&mut e, Some(&raw)).unwrap();
            let path = s.action_path(&e.key);
            let text = fs::read_to_string(&path).unwrap();
            fs::write(&path, damage(&text)).unwrap();
            let v = s.verify();
            assert_eq!(v.problems.len(), 1, "{what}: {:?}", v.problems);
            assert!(!path.exists(), "{what}: moved aside");
            assert!(s.lookup_usable(&e.key).is_none(), "{what}");
            assert!(s.verify().problems.is_empty(), "{what}");
        }
    }

    #[test]
    fn gc_removes_old_temporaries_only() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        let d = dir.path().join("blobs/ab");
        fs::create_dir_all(&d).unwrap();
        let (young, old) = (d.join(".x.h.1.2.3.tmp"), d.join(".y.h.1.2.3.tmp"));
        fs::write(&young, b"at work").unwrap();
        fs::write(&old, b"crashed").unwrap();
        fs::File::options()
            .append(true)
            .open(&old)
            .unwrap()
            .set_modified(SystemTime::now() - GC_GRACE - Duration::from_secs(1))
            .unwrap();
        let r = s.gc(None, None);
        assert_eq!((r.temporaries, r.bytes), (1, 7));
        assert!(young.exists() && !old.exists());
    }

    #[test]
    fn locks_exclude_and_release() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        let key = "cd".repeat(32);
        let g = s.try_lock(&key).unwrap().expect("first lock");
        assert!(s.try_lock(&key).unwrap().is_none());
        drop(g);
        assert!(s.try_lock(&key).unwrap().is_some());
    }

    #[test]
    fn lock_of_a_dead_process_is_broken() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        let key = "ef".repeat(32);
        let path = dir.path().join("locks").join(format!("{key}.lock"));
        // No live process has a pid this large on Linux (pid_max is at most 2^22).
        fs::write(&path, format!("{} 999999999\n", crate::durable::hostname())).unwrap();
        assert!(
            s.try_lock(&key).unwrap().is_none(),
            "first attempt breaks the stale lock"
        );
        assert!(s.try_lock(&key).unwrap().is_some());
    }

    #[test]
    fn lock_of_another_host_is_broken_only_when_stale() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        let key = "fa".repeat(32);
        let path = dir.path().join("locks").join(format!("{key}.lock"));
        // A holder on another host: its pid cannot be checked here, only its heartbeat.
        fs::write(&path, "some-other-host 1\n").unwrap();
        assert!(s.try_lock(&key).unwrap().is_none());
        assert!(
            s.try_lock(&key).unwrap().is_none(),
            "a beating lock is kept"
        );
        let old = SystemTime::now() - STALE_AFTER - Duration::from_secs(5);
        fs::File::options()
            .append(true)
            .open(&path)
            .unwrap()
            .set_modified(old)
            .unwrap();
        assert!(s.try_lock(&key).unwrap().is_none(), "breaks the stale lock");
        assert!(s.try_lock(&key).unwrap().is_some());
    }

    /// Hosts whose locks do not exclude each other (a file system without working `O_EXCL`)
    /// write the same key at once: every reader sees no entry or a complete one whose blob
    /// verifies, never a partial file, and the store verifies clean afterwards.
    #[test]
    fn concurrent_writers_of_one_key_never_damage_the_store() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        let raw: Vec<u8> = (0..200_000u32).map(|i| (i % 251) as u8).collect();
        let key = "9a".repeat(32);
        let writers_done = AtomicU64::new(0);
        let seen = AtomicU64::new(0);
        std::thread::scope(|scope| {
            for w in 0..4u64 {
                let (s, raw, key, done) = (&s, &raw, &key, &writers_done);
                scope.spawn(move || {
                    for round in 0..25 {
                        // What differs between two hosts' runs: timing metadata only.
                        let mut e = entry(key, raw);
                        e.seconds = (w * 100 + round) as f64;
                        e.created = w * 1000 + round;
                        s.put(&mut e, Some(raw)).unwrap();
                    }
                    done.fetch_add(1, Ordering::Release);
                });
            }
            for _ in 0..2 {
                let (s, raw, key, done, seen) = (&s, &raw, &key, &writers_done, &seen);
                scope.spawn(move || {
                    while done.load(Ordering::Acquire) < 4 {
                        if let Some(e) = s.lookup_usable(key) {
                            assert_eq!(e.digest, blake3::hash(raw).to_hex().to_string());
                            assert_eq!(s.read_blob(&e.digest).as_deref(), Some(&raw[..]));
                            seen.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                });
            }
        });
        assert!(seen.load(Ordering::Relaxed) > 0, "readers saw the entry");
        let v = s.verify();
        assert!(v.problems.is_empty(), "{:?}", v.problems);
        assert_eq!((v.blobs_checked, v.entries_checked), (1, 1));
        // No temporary file is left behind.
        let leftovers: Vec<PathBuf> = files_under(dir.path())
            .into_iter()
            .filter(|p| p.to_string_lossy().ends_with(".tmp"))
            .collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
    }

    #[test]
    fn gc_keeps_what_is_asked_and_drops_orphan_blobs() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::open(dir.path()).unwrap();
        let (a, b) = (vec![1u8; 100], vec![2u8; 100]);
        let mut ea = entry(&"aa".repeat(32), &a);
        let mut eb = entry(&"bb".repeat(32), &b);
        s.put(&mut ea, Some(&a)).unwrap();
        s.put(&mut eb, Some(&b)).unwrap();
        let keep: BTreeSet<String> = [ea.key.clone()].into();
        // A blob no entry names is kept while young (a writer may be about to name it).
        let r = s.gc(Some(&keep), None);
        assert_eq!((r.entries, r.blobs), (1, 0));
        let aged = SystemTime::now() - GC_GRACE - Duration::from_secs(5);
        for p in files_under(&dir.path().join("blobs")) {
            fs::File::options()
                .append(true)
                .open(&p)
                .unwrap()
                .set_modified(aged)
                .unwrap();
        }
        let r = s.gc(Some(&keep), None);
        assert_eq!((r.entries, r.blobs), (0, 1));
        assert!(s.lookup(&ea.key).is_some() && s.lookup(&eb.key).is_none());
        assert!(s.verify().problems.is_empty());
    }
}
