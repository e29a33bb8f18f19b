//! Housekeeping of an output directory: the files it holds for nodes its pipeline no longer
//! has (the variants of a sweep since narrowed, the stages since removed), and the lock that
//! keeps `clean` from removing files while a run writes.
//!
//! Each node's files are listed in its manifest (`<output>/.wavedb/<node>.json`,
//! [`super::outdir`]); a manifest of this pipeline that no node of the graph owns is stale. Only
//! paths a stale manifest lists are ever removed, and never one that a current node's
//! manifest also lists, nor one reached through a symbolic link, so files the user put there
//! (or linked from elsewhere) stay.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::Graph;
#[cfg(test)]
use super::outdir::MANIFESTS;
use super::outdir::Manifest;

/// One stale node's files.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StaleNode {
    /// The node's id, or its manifest's file stem for manifests that do not record it.
    pub node: String,
    /// Its manifest, as text.
    pub manifest: String,
    /// Its files that exist, relative to the output directory: what [`remove`] removes.
    pub files: Vec<String>,
    #[serde(skip)]
    manifest_path: PathBuf,
    /// Every path it lists that is its own (not a current node's), existing or not: the
    /// directories they lie in are candidates for removal once empty.
    #[serde(skip)]
    listed: Vec<String>,
}

/// True when no part of `rel` below `out_dir` that exists is a symbolic link.
fn no_link_below(out_dir: &Path, rel: &str) -> bool {
    let mut p = out_dir.to_path_buf();
    for c in Path::new(rel).components() {
        p.push(c);
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => return false,
            Ok(_) => {}
            Err(_) => return true,
        }
    }
    true
}

/// `rel` names a regular file inside `out_dir`, reached without a symbolic link.
fn own_file(out_dir: &Path, rel: &str) -> bool {
    no_link_below(out_dir, rel)
        && std::fs::symlink_metadata(out_dir.join(rel)).is_ok_and(|m| m.file_type().is_file())
}

/// The stale nodes of `out_dir` for graph `g`, in manifest name order. Manifests another
/// pipeline wrote are not this pipeline's to judge and are left out.
pub fn find(g: &Graph, out_dir: &Path) -> Vec<StaleNode> {
    let owned: BTreeSet<PathBuf> = g
        .nodes
        .iter()
        .map(|n| Manifest::path(out_dir, &n.meta.id))
        .collect();
    let paths: Vec<PathBuf> = Manifest::all(out_dir)
        .into_iter()
        .filter(|p| !owned.contains(p))
        .collect();
    // Files a current node lists are never another's to remove.
    let kept: BTreeSet<String> = owned
        .iter()
        .filter_map(|p| Manifest::read(p))
        .flat_map(|m| m.files)
        .collect();
    paths
        .into_iter()
        .filter_map(|path| {
            let m = Manifest::read(&path)?;
            if !m.pipeline.is_empty() && m.pipeline != g.pipeline.name {
                return None;
            }
            let node = if m.node.is_empty() {
                path.file_stem()?.to_string_lossy().into_owned()
            } else {
                m.node
            };
            let listed: Vec<String> = m
                .files
                .into_iter()
                .filter(|f| !kept.contains(f) && crate::pipeline::safe_relative_path(f).is_ok())
                .collect();
            let files = listed
                .iter()
                .filter(|f| own_file(out_dir, f))
                .cloned()
                .collect();
            Some(StaleNode {
                node,
                manifest: path.display().to_string(),
                files,
                manifest_path: path,
                listed,
            })
        })
        .collect()
}

/// The nodes of `g` that write files but have no manifest in `out_dir` yet: their files are
/// not known there, so a stale node listing the same paths could take them.
pub fn unwritten(g: &Graph, out_dir: &Path) -> Vec<String> {
    g.nodes
        .iter()
        .filter(|n| n.kind.writes_files() && !Manifest::path(out_dir, &n.meta.id).is_file())
        .map(|n| n.meta.id.clone())
        .collect()
}

/// What [`remove`] removed, and what it could not.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Removed {
    /// Files removed (the manifests not counted).
    pub files: usize,
    /// Their bytes.
    pub bytes: u64,
    /// Directories left empty and removed.
    pub dirs: usize,
    /// What could not be removed, and why.
    pub errors: Vec<String>,
}

/// Removes the stale nodes' files, then the manifest of each node whose files are all gone (a
/// node with a file that could not be removed keeps its manifest, listing it), then the
/// directories their paths leave empty. It goes on after an error, so one stubborn file does
/// not leave the rest; the errors are reported in [`Removed::errors`].
pub fn remove(out_dir: &Path, stale: &[StaleNode]) -> Removed {
    let mut r = Removed::default();
    let mut parents: BTreeSet<PathBuf> = BTreeSet::new();
    for s in stale {
        let mut all = true;
        for f in &s.files {
            let path = out_dir.join(f);
            let bytes = std::fs::symlink_metadata(&path).map_or(0, |m| m.len());
            match std::fs::remove_file(&path) {
                Ok(()) => {
                    r.files += 1;
                    r.bytes += bytes;
                }
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    all = false;
                    r.errors
                        .push(format!("cannot remove {}: {e}", path.display()));
                }
            }
        }
        for f in &s.listed {
            let mut dir = Path::new(f).parent();
            while let Some(d) = dir
                && !d.as_os_str().is_empty()
            {
                parents.insert(d.to_path_buf());
                dir = d.parent();
            }
        }
        if all {
            match std::fs::remove_file(&s.manifest_path) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => r.errors.push(format!("cannot remove {}: {e}", s.manifest)),
            }
        }
    }
    // Deepest first, so a directory emptied by removing its subdirectories goes too; one that
    // still holds anything (another node's files, the user's) fails to go and stays, and one
    // reached through a link is not touched.
    let mut dirs: Vec<PathBuf> = parents.into_iter().collect();
    dirs.sort_by_key(|d| std::cmp::Reverse(d.components().count()));
    for d in dirs {
        let rel = d.to_string_lossy();
        if no_link_below(out_dir, &rel) && std::fs::remove_dir(out_dir.join(&d)).is_ok() {
            r.dirs += 1;
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::Pipeline;

    fn write(path: &Path, text: &str) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    }

    fn tiny() -> Graph {
        let text = include_str!("../../tests/data/tiny.toml");
        Graph::build(Pipeline::parse(Path::new("tiny.toml"), text, &[]).unwrap()).unwrap()
    }

    fn manifest(node: &str, files: &[&str]) -> String {
        serde_json::json!({ "node": node, "key": "k", "files": files }).to_string()
    }

    /// Only files a stale manifest lists go: not those a current node also lists, not paths
    /// outside the output directory, not the user's files beside them.
    #[test]
    fn removes_only_the_stale_nodes_own_files() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        let g = tiny();
        let current = Manifest::path(&out, "report");
        write(
            &current,
            &manifest("report", &["shared.txt", "report.html"]),
        );
        let gone = out.join(MANIFESTS).join("mesh_alpha=9_.json");
        write(
            &gone,
            &manifest(
                "mesh[alpha=9]",
                &[
                    "shared.txt",
                    "a/b/old.txt",
                    "a/c/old.txt",
                    "../escape.txt",
                    "missing.txt",
                ],
            ),
        );
        for f in [
            "shared.txt",
            "report.html",
            "a/b/old.txt",
            "a/c/old.txt",
            "a/c/mine.txt",
        ] {
            write(&out.join(f), "x");
        }
        write(&tmp.path().join("escape.txt"), "x");
        write(&out.join(MANIFESTS).join("notes.txt"), "not a manifest");

        let found = find(&g, &out);
        assert_eq!(found.len(), 1);
        assert_eq!(found[0].node, "mesh[alpha=9]");
        assert_eq!(found[0].manifest, gone.display().to_string());
        assert_eq!(found[0].files, ["a/b/old.txt", "a/c/old.txt"]);
        let r = remove(&out, &found);
        assert_eq!(
            r,
            Removed {
                files: 2,
                bytes: 2,
                dirs: 1,
                errors: vec![],
            }
        );
        assert!(!gone.exists() && current.is_file());
        assert!(!out.join("a/b").exists(), "emptied directories go");
        for kept in ["shared.txt", "report.html", "a/c/mine.txt", "../escape.txt"] {
            assert!(out.join(kept).is_file(), "{kept} stays");
        }
        assert!(find(&g, &out).is_empty());
    }

    /// A directory reached through a symbolic link (a variant kept on another disk, say) is
    /// not the output directory's: nothing in it is removed, nor the link.
    #[test]
    fn files_behind_a_link_stay() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("out");
        let elsewhere = tmp.path().join("elsewhere");
        write(&elsewhere.join("meshes/frame_0000.ply"), "x");
        std::fs::create_dir_all(out.join("v")).unwrap();
        std::os::unix::fs::symlink(&elsewhere, out.join("v/linked")).unwrap();
        write(&out.join("v/own.txt"), "x");
        std::os::unix::fs::symlink(out.join("v/own.txt"), out.join("v/file-link.txt")).unwrap();
        write(
            &out.join(MANIFESTS).join("gone.json"),
            &manifest(
                "gone",
                &[
                    "v/linked/meshes/frame_0000.ply",
                    "v/own.txt",
                    "v/file-link.txt",
                ],
            ),
        );
        let found = find(&tiny(), &out);
        assert_eq!(found[0].files, ["v/own.txt"]);
        let r = remove(&out, &found);
        assert_eq!((r.files, r.dirs), (1, 0), "{r:?}");
        assert!(elsewhere.join("meshes/frame_0000.ply").is_file());
        assert!(out.join("v/linked").is_symlink() && out.join("v/file-link.txt").is_symlink());
    }

    /// A manifest another pipeline wrote in the same directory is not this pipeline's stale
    /// node; one written before manifests named their pipeline is.
    #[test]
    fn another_pipelines_nodes_are_not_stale() {
        let tmp = tempfile::tempdir().unwrap();
        let other =
            serde_json::json!({ "node": "x", "pipeline": "other", "key": "k", "files": [] });
        write(
            &tmp.path().join(MANIFESTS).join("x.json"),
            &other.to_string(),
        );
        write(
            &tmp.path().join(MANIFESTS).join("y.json"),
            &manifest("y", &[]),
        );
        let found = find(&tiny(), tmp.path());
        let nodes: Vec<&str> = found.iter().map(|s| s.node.as_str()).collect();
        assert_eq!(nodes, ["y"]);
    }

    /// After a file or two were removed by hand (or a `clean` was stopped), the directories
    /// they leave go with the rest.
    #[test]
    fn a_clean_stopped_part_way_is_finished_by_the_next() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path();
        write(
            &out.join(MANIFESTS).join("gone.json"),
            &manifest("gone", &["v/m/a.ply", "v/p/b.png"]),
        );
        std::fs::create_dir_all(out.join("v/m")).unwrap();
        write(&out.join("v/p/b.png"), "x");
        let found = find(&tiny(), out);
        assert_eq!(found[0].files, ["v/p/b.png"]);
        let r = remove(out, &found);
        assert_eq!((r.files, r.dirs), (1, 3), "{r:?}");
        assert!(!out.join("v").exists());
    }

    /// Manifests written before they recorded the node are named by their file stem.
    #[test]
    fn an_old_manifest_is_named_by_its_file() {
        let tmp = tempfile::tempdir().unwrap();
        let g = tiny();
        let old = tmp.path().join(MANIFESTS).join("select_alpha=2_.json");
        write(&old, r#"{"key":"k","files":[]}"#);
        let found = find(&g, tmp.path());
        assert_eq!(found.len(), 1);
        assert_eq!(found[0].node, "select_alpha=2_");
        assert!(found[0].files.is_empty());
    }
}
