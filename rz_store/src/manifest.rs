//! Crash-safe checkpoint folders: a manifest of every file's size and CRC-32, written last, the
//! commit by renames, and the choice of the folder to load.
//!
//! A checkpoint is written to `checkpoint.tmp/`, its files synced, `manifest.json` added; then
//! `checkpoint/` (if any, and complete; a damaged one is deleted) is renamed to
//! `checkpoint.old/`, `checkpoint.tmp/` to `checkpoint/`, and `checkpoint.old/` removed. At every point of that sequence a run killed (SIGKILL, power
//! loss after the syncs) keeps a complete checkpoint: `checkpoint/`, or `checkpoint.old/` when
//! the kill fell between the two renames. Loading takes `checkpoint/` when its files match its
//! manifest, else `checkpoint.old/` (and says why); a checkpoint written before manifests
//! existed (no `manifest.json`) is taken as it is.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

use crate::error::{StoreError, io, read_json, write_json};

/// The folder of the current checkpoint.
pub const CURRENT: &str = "checkpoint";
/// The previous checkpoint while a new one is committed.
pub const OLD: &str = "checkpoint.old";
/// Where a checkpoint is written before it is committed.
pub const TMP: &str = "checkpoint.tmp";
/// The manifest's file name inside a checkpoint folder.
pub const MANIFEST: &str = "manifest.json";
/// Format version of `manifest.json`.
pub const FORMAT: u32 = 1;

/// `manifest.json`: every other file of the checkpoint folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Format version.
    pub format: u32,
    /// The files, by path relative to the folder (`/`-separated), sorted.
    pub files: Vec<ManifestEntry>,
}

/// One file of a [`Manifest`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestEntry {
    /// Path relative to the checkpoint folder.
    pub path: String,
    /// Size in bytes.
    pub bytes: u64,
    /// CRC-32 (IEEE) of the contents.
    pub crc32: u32,
}

/// The checkpoint folder chosen for loading.
#[derive(Clone, Debug, PartialEq)]
pub struct Located {
    /// `RUN/checkpoint` or `RUN/checkpoint.old`.
    pub path: PathBuf,
    /// Why `checkpoint/` was not used, when the previous checkpoint was taken instead.
    pub fallback: Option<String>,
}

fn files_under(root: &Path, rel: &str, out: &mut Vec<String>) -> Result<(), StoreError> {
    let dir = root.join(rel);
    for entry in std::fs::read_dir(&dir).map_err(io(&dir))? {
        let entry = entry.map_err(io(&dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let path = if rel.is_empty() {
            name
        } else {
            format!("{rel}/{name}")
        };
        if entry.file_type().map_err(io(&dir))?.is_dir() {
            files_under(root, &path, out)?;
        } else if path != MANIFEST {
            out.push(path);
        }
    }
    Ok(())
}

/// Syncs every file under `folder` to disk, then writes its manifest (synced too).
pub fn write_manifest(folder: &Path) -> Result<Manifest, StoreError> {
    let mut paths = Vec::new();
    files_under(folder, "", &mut paths)?;
    paths.sort();
    let mut files = Vec::with_capacity(paths.len());
    for rel in paths {
        let path = folder.join(&rel);
        let bytes = std::fs::read(&path).map_err(io(&path))?;
        sync(&path)?;
        files.push(ManifestEntry {
            path: rel,
            bytes: bytes.len() as u64,
            crc32: crc32fast::hash(&bytes),
        });
    }
    let manifest = Manifest {
        format: FORMAT,
        files,
    };
    let path = folder.join(MANIFEST);
    write_json(&path, &manifest)?;
    sync(&path)?;
    sync_dir(folder);
    Ok(manifest)
}

fn sync(path: &Path) -> Result<(), StoreError> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(io(path))
}

/// Syncs a folder's entries (renames) where the platform allows it; best effort.
fn sync_dir(dir: &Path) {
    if let Ok(f) = std::fs::File::open(dir) {
        let _ = f.sync_all();
    }
}

/// Makes `run/checkpoint.tmp` the current checkpoint (see the module docs). A damaged
/// `checkpoint/` (one a resume fell back from) is deleted first, so that `checkpoint.old/`, the
/// complete one, stays until the new checkpoint is in place.
pub fn commit(run: &Path) -> Result<(), StoreError> {
    let (tmp, current, old) = (run.join(TMP), run.join(CURRENT), run.join(OLD));
    if current.exists() && verify(&current).is_err() {
        std::fs::remove_dir_all(&current).map_err(io(&current))?;
    }
    if current.exists() {
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        std::fs::rename(&current, &old).map_err(io(&current))?;
    }
    std::fs::rename(&tmp, &current).map_err(io(&current))?;
    sync_dir(run);
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    Ok(())
}

/// Why `folder` is not a complete checkpoint, or `Ok` when it is.
pub fn verify(folder: &Path) -> Result<(), String> {
    if !folder.is_dir() {
        return Err("is missing".into());
    }
    let manifest_path = folder.join(MANIFEST);
    if !manifest_path.is_file() {
        // Written before manifests existed: taken as it is (loading checks what it reads).
        return if folder.join("state.json").is_file() {
            Ok(())
        } else {
            Err("is incomplete (no manifest.json, no state.json)".into())
        };
    }
    let manifest: Manifest =
        read_json(&manifest_path).map_err(|e| format!("has an unreadable manifest ({e})"))?;
    if manifest.format != FORMAT {
        return Err(format!(
            "has a manifest of format {} (this build reads {FORMAT})",
            manifest.format
        ));
    }
    for f in &manifest.files {
        let bytes = std::fs::read(folder.join(&f.path))
            .map_err(|e| format!("lacks a file of its manifest ({}: {e})", f.path))?;
        if bytes.len() as u64 != f.bytes {
            return Err(format!(
                "damaged: {} has {} bytes, its manifest says {} (cut mid-write?)",
                f.path,
                bytes.len(),
                f.bytes
            ));
        }
        let crc = crc32fast::hash(&bytes);
        if crc != f.crc32 {
            return Err(format!(
                "damaged: {} has CRC-32 {crc:08x}, its manifest says {:08x}",
                f.path, f.crc32
            ));
        }
    }
    Ok(())
}

/// Whether the run folder has a checkpoint to load, complete or not (`checkpoint/` or
/// `checkpoint.old/`).
pub fn has_checkpoint(run: &Path) -> bool {
    run.join(CURRENT).is_dir() || run.join(OLD).is_dir()
}

/// The checkpoint folder of `run` to load: `checkpoint/` when complete, else
/// `checkpoint.old/` when that is (with the reason in [`Located::fallback`]); an error naming
/// both problems when neither is.
pub fn locate(run: &Path) -> Result<Located, StoreError> {
    let current = run.join(CURRENT);
    let why = match verify(&current) {
        Ok(()) => {
            return Ok(Located {
                path: current,
                fallback: None,
            });
        }
        Err(why) => why,
    };
    let old = run.join(OLD);
    match verify(&old) {
        Ok(()) => Ok(Located {
            fallback: Some(format!(
                "{CURRENT}/ {why}: using the previous checkpoint, {OLD}/"
            )),
            path: old,
        }),
        Err(old_why) if old.exists() => Err(StoreError::Checkpoint {
            path: current,
            reason: format!("{why}, and {OLD}/ {old_why}"),
        }),
        Err(_) => Err(StoreError::Checkpoint {
            path: current,
            reason: if why == "is missing" {
                "no checkpoint (missing)".into()
            } else {
                format!("{why}, and there is no previous checkpoint ({OLD}/)")
            },
        }),
    }
}

/// The CRC-32 of the file at `path`: how a report recognises the very weights it judged (an
/// agent retrained into the same folder has other weights, so nothing trained against the
/// former one is reused).
pub fn file_crc32(path: &Path) -> Result<u32, StoreError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    Ok(crc32fast::hash(&bytes))
}
