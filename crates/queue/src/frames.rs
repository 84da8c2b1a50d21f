//! Frames in files beside the store (issue 26): at 15 KB a frame (n = 25) and 61 frames a
//! job, a campaign of 10^5 jobs holds 92 GB of frames, which a database file should not
//! have to carry through every backup, shard export and page cache. A store may name a
//! frames folder (`store_settings.frames_dir`, an absolute path; `Store::set_frames_dir`);
//! a frame stored while it does is written to a NumPy file (`.npy` format 1.0:
//! little-endian f64 of shape (nodes, 3), readable by `numpy.load` and any reader of that
//! format) named by the SHA-256 of its numbers, the checksum its row keeps, under a
//! subfolder of the checksum's first two digits; its row keeps the job, index, time, node
//! count and checksum with `in_file = 1` and no data.
//!
//! Content addressing makes the files write-once: a file of that name holds those
//! numbers, whichever job and attempt wrote them (a resumed attempt writes the same
//! files again, as it writes the same rows), so a file is never changed, is written
//! whole through a rename and synced before the transaction that names it commits, and
//! one frame shared by many jobs is one file. A reader checks what it read against the
//! row's checksum: a missing, cut or changed file is an error naming the file and the
//! frame, never a wrong picture. Files no row names (a truncated or retried attempt's,
//! a crash between a file and its row) are removed by `Store::collect_frame_files`, only
//! once older than [`GC_AGE_S`] (a writer that finds its file already there touches it,
//! so a file about to be named again is never that old).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use sqlx::Row;

use crate::error::QueueError;
use crate::open::{checksum, Store};
use crate::types::SampleRow;

/// The magic of a NumPy file.
const MAGIC: &[u8] = b"\x93NUMPY";

/// A file no row names is removed only when its last write or use is older than this
/// (seconds): a worker writes its frames' files before the transaction that names them,
/// which commits within seconds (a checkpoint's transaction; the store's busy timeout is
/// 30 s, PostgreSQL's tries of an operation a few minutes).
pub const GC_AGE_S: f64 = 3600.0;

/// Where the frame of checksum `sum` lives under the frames folder `dir`.
pub fn frame_path(dir: &Path, sum: &str) -> PathBuf {
    dir.join(sum.get(..2).unwrap_or("00")).join(format!("{sum}.npy"))
}

/// The NumPy file of a frame's numbers (little-endian f64, 3 a node).
pub(crate) fn npy(data: &[u8]) -> Vec<u8> {
    debug_assert!(data.len().is_multiple_of(24), "3 f64 a node");
    let nodes = data.len() / 24;
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({nodes}, 3), }}");
    // magic, version and length (10 bytes), then the header padded with spaces and ended
    // by a newline to a multiple of 64 bytes, as the format asks
    let total = (10 + header.len() + 1).div_ceil(64) * 64;
    while 10 + header.len() + 1 < total {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(total + data.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// The numbers of a NumPy file as `npy` writes them, or why it is not one.
pub(crate) fn numbers(file: &[u8]) -> Result<&[u8], String> {
    if file.len() < 10 || &file[..6] != MAGIC {
        return Err("not a NumPy file".into());
    }
    if file[6] != 1 {
        return Err(format!("NumPy format {}.{}, not 1.0", file[6], file[7]));
    }
    let len = u16::from_le_bytes([file[8], file[9]]) as usize;
    let Some(header) = file.get(10..10 + len) else { return Err("its header is cut short".into()) };
    let header = std::str::from_utf8(header).map_err(|_| "its header is not text".to_string())?;
    if !header.contains("'descr': '<f8'") || !header.contains("'fortran_order': False") {
        return Err(format!("not little-endian f64 in C order: {}", header.trim()));
    }
    let data = &file[10 + len..];
    if !data.len().is_multiple_of(24) || !header.contains(&format!("'shape': ({}, 3)", data.len() / 24)) {
        return Err(format!(
            "{} bytes of numbers, not the shape its header says: {}",
            data.len(),
            header.trim()
        ));
    }
    Ok(data)
}

fn io_error(path: &Path, what: &str, e: std::io::Error) -> QueueError {
    QueueError::FrameFile { path: path.display().to_string(), why: format!("cannot {what}: {e}") }
}

/// Writes the file of a frame of checksum `sum` (the SHA-256 of `data`) under `dir`,
/// unless that file is there with those bytes, which is then touched (see [`GC_AGE_S`]).
/// Written to a temporary name, synced, renamed, and the folder synced: once this
/// returns, the file survives a crash of the machine.
pub(crate) fn write(dir: &Path, sum: &str, data: &[u8]) -> Result<(), QueueError> {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let path = frame_path(dir, sum);
    let bytes = npy(data);
    if std::fs::read(&path).is_ok_and(|old| old == bytes) {
        match touch(&path) {
            Ok(true) => return Ok(()),
            // renamed aside or removed meanwhile (by a collection of unnamed files): the
            // name no longer holds the file touched, so it is written again below
            Ok(false) => {}
            Err(e) => return Err(io_error(&path, "touch", e)),
        }
    }
    let folder = path.parent().expect("a frame's path has a folder");
    if !folder.is_dir() {
        std::fs::create_dir_all(folder).map_err(|e| io_error(folder, "create the folder", e))?;
        // the new subfolder's entry in the frames folder, durable before any file in it
        sync_folder(dir)?;
    }
    let k = NEXT.fetch_add(1, Ordering::Relaxed);
    // unique among the hosts that share the folder: the process, a counter, the clock
    let nanos =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let tmp = folder.join(format!(".{sum}.{}.{k}.{nanos}.tmp", std::process::id()));
    let written = std::fs::File::create(&tmp).and_then(|mut f| {
        f.write_all(&bytes)?;
        f.sync_all()
    });
    if let Err(e) = written.and_then(|()| std::fs::rename(&tmp, &path)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_error(&path, "write", e));
    }
    sync_folder(folder)
}

/// Makes a folder's entries durable (its new files and subfolders survive a crash).
fn sync_folder(d: &Path) -> Result<(), QueueError> {
    std::fs::File::open(d).and_then(|f| f.sync_all()).map_err(|e| io_error(d, "sync the folder", e))
}

/// Creates a frames folder and its 256 subfolders, each made durable in its parent, so that
/// a file written into one survives a crash with its folder.
fn prepare_folder(dir: &Path) -> Result<(), QueueError> {
    std::fs::create_dir_all(dir).map_err(|e| io_error(dir, "create the folder", e))?;
    for b in 0..=255u32 {
        let sub = dir.join(format!("{b:02x}"));
        std::fs::create_dir_all(&sub).map_err(|e| io_error(&sub, "create the folder", e))?;
    }
    sync_folder(dir)?;
    if let Some(parent) = dir.parent() {
        sync_folder(parent)?;
    }
    Ok(())
}

/// Sets the time of the file at `path` to now, and says whether the name still holds the
/// file touched afterwards (false: it was gone, or renamed aside, meanwhile).
fn touch(path: &Path) -> std::io::Result<bool> {
    use std::os::unix::fs::MetadataExt;
    let f = match std::fs::OpenOptions::new().append(true).open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(e),
    };
    f.set_modified(std::time::SystemTime::now())?;
    let touched = f.metadata()?;
    Ok(std::fs::metadata(path).is_ok_and(|now| now.dev() == touched.dev() && now.ino() == touched.ino()))
}

/// The numbers of the frame of checksum `sum` under `dir`, checked against it; the error
/// says what is wrong with the file.
pub(crate) fn read(dir: &Path, sum: &str) -> Result<Vec<u8>, String> {
    let path = frame_path(dir, sum);
    let file = std::fs::read(&path).map_err(|e| format!("its file {}: {e}", path.display()))?;
    let data = numbers(&file).map_err(|why| format!("its file {}: {why}", path.display()))?;
    if checksum(data) != sum {
        return Err(format!("its file {}: checksum mismatch", path.display()));
    }
    Ok(data.to_vec())
}

/// The files under a frames folder's subfolder `sub` (two hex digits), with their
/// checksums (empty for a temporary file) and the age of their last write in seconds.
pub(crate) fn files_in(dir: &Path, sub: &str) -> Vec<(String, PathBuf, f64)> {
    let Ok(entries) = std::fs::read_dir(dir.join(sub)) else { return Vec::new() };
    let mut out = Vec::new();
    for e in entries.flatten() {
        let path = e.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else { continue };
        // a file a collection that died had renamed aside: put back, then judged afresh
        if let Some(sum) = name.strip_suffix(".npy.collecting") {
            let back = path.with_file_name(format!("{sum}.npy"));
            if !back.exists() && std::fs::rename(&path, &back).is_ok() {
                out.push((sum.to_string(), back, 0.0));
            } else if back.exists() {
                // written again meanwhile: the copy aside is a leftover, removed when old
                out.push((String::new(), path.clone(), age_of(&path).unwrap_or(0.0)));
            }
            continue;
        }
        // a frame's file, or the temporary file of a write that died (named by no row)
        let sum = match name.strip_suffix(".npy") {
            Some(sum) => sum,
            None if name.starts_with('.') && name.ends_with(".tmp") => "",
            None => continue,
        };
        let age = age_of(&path).unwrap_or(0.0);
        out.push((sum.to_string(), path, age));
    }
    out
}

/// Where a store's frames are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FramesHome {
    /// The frames folder new frames are written to (None: into the database).
    pub dir: Option<PathBuf>,
    /// Frames whose numbers are in the database, and their bytes.
    pub in_database: (i64, i64),
    /// Frames whose numbers are in files, and the distinct files they name.
    pub in_files: (i64, i64),
}

/// What a move of frames between the database and the files did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FramesMoved {
    /// Frames moved.
    pub moved: i64,
    /// Frames left where they were because they are damaged (named, with why).
    pub damaged: Vec<String>,
    /// Frames still in the other home at the end (written there meanwhile by a worker
    /// that read the setting before it changed; a second move takes them).
    pub left: i64,
}

/// What a removal of the files no frame names did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FramesCollected {
    /// Files removed (no row names them, older than the age given), and their bytes.
    pub removed: (u64, u64),
    /// Files kept.
    pub kept: u64,
}

/// The age in seconds of the file at `path` (its last write or touch), if it is there.
fn age_of(path: &Path) -> Option<f64> {
    let modified = std::fs::metadata(path).and_then(|m| m.modified()).ok()?;
    Some(std::time::SystemTime::now().duration_since(modified).map_or(0.0, |d| d.as_secs_f64()))
}

/// What a move does to one frame: its new data (from its checksum and old data), or why not.
type Turn<'a> = dyn Fn(&str, Vec<u8>) -> Result<Vec<u8>, String> + Sync + 'a;

/// A page of frames of one home, after a (job, index) key.
type FramePage = Vec<(i64, i64, String, Vec<u8>)>;

const SETTING: &str = "frames_dir";

/// The frames folder the store names, read on `on` (a pool, or a transaction), with
/// `lock` after the query on PostgreSQL (`FOR SHARE`, `FOR UPDATE`; SQLite's write
/// transaction excludes a change of the setting anyway).
async fn setting_on<'e>(
    on: impl sqlx::Executor<'e, Database = sqlx::Any>,
    backend: crate::open::Backend,
    lock: &str,
) -> Result<Option<PathBuf>, sqlx::Error> {
    let lock = if backend == crate::open::Backend::Postgres { lock } else { "" };
    let row: Option<(String,)> =
        sqlx::query_as(&format!("SELECT value FROM store_settings WHERE key = $1 {lock}"))
            .bind(SETTING)
            .fetch_optional(on)
            .await?;
    Ok(row.map(|(v,)| PathBuf::from(v)))
}

/// The frames folder the store names, read in the write transaction `tx` (on PostgreSQL
/// with a share lock on the setting's row: a change of the setting waits for the
/// transaction, so a row stored without its numbers is never left naming a folder the
/// store no longer names).
pub(crate) async fn frames_dir_in(
    tx: &mut sqlx::Transaction<'static, sqlx::Any>,
    backend: crate::open::Backend,
) -> Result<Option<PathBuf>, sqlx::Error> {
    setting_on(&mut **tx, backend, "FOR SHARE").await
}

impl Store {
    /// The frames folder this store writes new frames to, if it names one.
    pub async fn frames_dir(&self) -> Result<Option<PathBuf>, QueueError> {
        setting_on(&self.reader, self.backend, "").await.map_err(self.db())
    }

    /// Names the folder new frames are written to (created if needed; an absolute path,
    /// as every worker of the store must find it), or with None has them written into
    /// the database again. Frames already stored stay where they are: see
    /// [`Store::move_frames_to_files`] and [`Store::move_frames_to_database`].
    pub async fn set_frames_dir(&self, dir: Option<&Path>) -> Result<(), QueueError> {
        let db = self.db();
        let text = match dir {
            Some(d) => Some(d.to_str().filter(|_| d.is_absolute()).ok_or_else(|| {
                QueueError::Query(format!(
                    "{}: the frames folder must be an absolute UTF-8 path (every worker of the store finds it by it)",
                    d.display()
                ))
            })?),
            None => None,
        };
        if let Some(d) = dir {
            prepare_folder(d)?;
        }
        // the check and the change in one write transaction (PostgreSQL: the setting's
        // row locked first, so workers storing rows under the old folder finish before the
        // count, and later ones see the new folder)
        let mut tx = self.begin().await?;
        let old = setting_on(&mut *tx, self.backend, "FOR UPDATE").await.map_err(&db)?;
        if let Some(old) = old.as_ref().filter(|o| Some(o.as_path()) != dir) {
            let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM frames WHERE in_file = 1")
                .fetch_one(&mut *tx)
                .await
                .map_err(&db)?;
            if n > 0 {
                return Err(QueueError::Query(format!(
                    "the store keeps {n} frames in files in {}; bring them into the database first (`settle frames --to database`){}",
                    old.display(),
                    if dir.is_some() { ", or name that folder" } else { "" }
                )));
            }
        }
        let q = match text {
            Some(v) => sqlx::query(
                "INSERT INTO store_settings (key, value) VALUES ($1, $2)
                 ON CONFLICT (key) DO UPDATE SET value = excluded.value",
            )
            .bind(SETTING)
            .bind(v),
            None => sqlx::query("DELETE FROM store_settings WHERE key = $1").bind(SETTING),
        };
        q.execute(&mut *tx).await.map_err(&db)?;
        tx.commit().await.map_err(&db)
    }

    /// Writes the files of `samples`' frames when the store names a frames folder (before
    /// the transaction that stores their rows), and returns that folder: the transaction
    /// then stores the rows without their numbers only if the store still names it
    /// ([`frames_dir_in`]).
    pub(crate) async fn write_frame_files(
        &self,
        samples: &[SampleRow],
    ) -> Result<Option<PathBuf>, QueueError> {
        if samples.iter().all(|s| s.frame.is_none()) {
            return Ok(None);
        }
        let Some(dir) = self.frames_dir().await? else { return Ok(None) };
        for frame in samples.iter().filter_map(|s| s.frame.as_ref()) {
            write(&dir, &checksum(frame), frame)?;
        }
        Ok(Some(dir))
    }

    /// Where this store's frames are, counted.
    pub async fn frames_home(&self) -> Result<FramesHome, QueueError> {
        let db = self.db();
        let (n, bytes): (i64, Option<i64>) =
            sqlx::query_as("SELECT COUNT(*), SUM(LENGTH(data)) FROM frames WHERE in_file = 0")
                .fetch_one(&self.reader)
                .await
                .map_err(&db)?;
        let (f, distinct): (i64, i64) =
            sqlx::query_as("SELECT COUNT(*), COUNT(DISTINCT checksum) FROM frames WHERE in_file = 1")
                .fetch_one(&self.reader)
                .await
                .map_err(&db)?;
        Ok(FramesHome {
            dir: self.frames_dir().await?,
            in_database: (n, bytes.unwrap_or(0)),
            in_files: (f, distinct),
        })
    }

    async fn frame_page(&self, in_file: bool, after: (i64, i64)) -> Result<FramePage, QueueError> {
        let sql = format!(
            "SELECT job_id, idx, checksum, data FROM frames WHERE in_file = {}
             AND job_id >= $1 AND (job_id > $1 OR idx > $2) ORDER BY job_id, idx LIMIT 256",
            i64::from(in_file)
        );
        let rows =
            sqlx::query(&sql).bind(after.0).bind(after.1).fetch_all(&self.reader).await.map_err(self.db())?;
        Ok(rows.iter().map(|r| (r.get(0), r.get(1), r.get(2), r.get(3))).collect())
    }

    /// Moves the frames whose numbers are in the database into files of `dir` (a page at
    /// a time: the files written, then their rows emptied in one transaction, each only
    /// if it still holds what was read), while workers may write. A frame whose data does
    /// not match its checksum stays, named in the answer.
    pub async fn move_frames_to_files(&self, dir: &Path) -> Result<FramesMoved, QueueError> {
        self.move_frames(Some(dir), &|sum, data: Vec<u8>| {
            if checksum(&data) != sum {
                return Err("checksum mismatch".into());
            }
            write(dir, sum, &data).map_err(|e| e.to_string())?;
            Ok(Vec::new())
        })
        .await
    }

    /// Moves the frames whose numbers are in files of `dir` back into the database. A
    /// file missing or damaged leaves its frame where it is, named in the answer.
    pub async fn move_frames_to_database(&self, dir: &Path) -> Result<FramesMoved, QueueError> {
        self.move_frames(None, &|sum, _| read(dir, sum)).await
    }

    /// The passes of a move: rows turned by `turn` (their new data, or why not) into files
    /// of the folder `into`, which each page's transaction checks the store still names,
    /// or (None) out of files into the database; until a pass moves nothing.
    async fn move_frames(&self, into: Option<&Path>, turn: &Turn<'_>) -> Result<FramesMoved, QueueError> {
        let from = into.is_none();
        let db = self.db();
        let mut out = FramesMoved::default();
        let mut damaged = std::collections::BTreeMap::new();
        for _pass in 0..3 {
            let mut moved = 0;
            let mut after = (i64::MIN, i64::MIN);
            loop {
                let page = self.frame_page(from, after).await?;
                let Some(last) = page.last() else { break };
                after = (last.0, last.1);
                let mut turned = Vec::new();
                for (job, idx, sum, data) in page {
                    match turn(&sum, data) {
                        Ok(new) => turned.push((job, idx, sum, new)),
                        Err(why) => {
                            damaged.insert((job, idx), format!("job {job} frame {idx} ({why})"));
                        }
                    }
                }
                let mut tx = self.begin().await?;
                if let Some(dir) = into {
                    if frames_dir_in(&mut tx, self.backend).await.map_err(&db)?.as_deref() != Some(dir) {
                        return Err(QueueError::Query(format!(
                            "{}: the store no longer names this frames folder; the move stopped ({} frames moved)",
                            dir.display(),
                            out.moved + moved
                        )));
                    }
                }
                let sql = format!(
                    "UPDATE frames SET in_file = {}, data = $4 WHERE job_id = $1 AND idx = $2 AND checksum = $3 AND in_file = {}",
                    i64::from(!from),
                    i64::from(from)
                );
                for (job, idx, sum, data) in &turned {
                    let q = sqlx::query(&sql).bind(job).bind(idx).bind(sum).bind(data);
                    moved += q.execute(&mut *tx).await.map_err(&db)?.rows_affected() as i64;
                }
                tx.commit().await.map_err(&db)?;
            }
            out.moved += moved;
            if moved == 0 {
                break;
            }
        }
        let (left,): (i64,) =
            sqlx::query_as(&format!("SELECT COUNT(*) FROM frames WHERE in_file = {}", i64::from(from)))
                .fetch_one(&self.reader)
                .await
                .map_err(&db)?;
        out.left = left - damaged.len() as i64;
        out.damaged = damaged.into_values().collect();
        Ok(out)
    }

    /// Removes one file found unnamed and old: first renamed out of its name (a writer that
    /// looks for it now writes it again), then its age and the rows naming it checked
    /// again (a writer may have touched it, or stored a row naming it, between the first
    /// look and the rename), and removed, or put back. Its bytes when removed.
    async fn collect_one(&self, sum: &str, path: &Path, min_age_s: f64) -> Result<Option<u64>, QueueError> {
        let gone = |e: &std::io::Error| e.kind() == std::io::ErrorKind::NotFound;
        if sum.is_empty() {
            // the temporary file of a write that died (or another collection's leftover)
            let bytes = std::fs::metadata(path).map_or(0, |m| m.len());
            return match std::fs::remove_file(path) {
                Ok(()) => Ok(Some(bytes)),
                Err(e) if gone(&e) => Ok(None),
                Err(e) => Err(io_error(path, "remove", e)),
            };
        }
        let aside = path.with_extension("npy.collecting");
        if std::fs::rename(path, &aside).is_err() {
            return Ok(None);
        }
        let (named,): (i64,) =
            sqlx::query_as("SELECT COUNT(*) FROM frames WHERE in_file = 1 AND checksum = $1")
                .bind(sum)
                .fetch_one(&self.reader)
                .await
                .map_err(self.db())?;
        if named > 0 || age_of(&aside).is_none_or(|age| age < min_age_s) {
            // put back, unless a writer wrote it again meanwhile (the same bytes)
            if !path.exists() {
                match std::fs::rename(&aside, path) {
                    Err(e) if !gone(&e) => return Err(io_error(path, "put back", e)),
                    _ => {}
                }
            } else {
                let _ = std::fs::remove_file(&aside);
            }
            return Ok(None);
        }
        let bytes = std::fs::metadata(&aside).map_or(0, |m| m.len());
        match std::fs::remove_file(&aside) {
            Ok(()) => Ok(Some(bytes)),
            // another collection's (it put the file back, or removed it)
            Err(e) if gone(&e) => Ok(None),
            Err(e) => Err(io_error(&aside, "remove", e)),
        }
    }

    /// Removes the files of `dir` that no frame of this store names and that were last
    /// written or used more than `min_age_s` seconds ago ([`GC_AGE_S`] for a store that
    /// workers may be writing), with the temporary files of writes that died. One
    /// subfolder at a time, each against the checksums the store names in it.
    pub async fn collect_frame_files(
        &self,
        dir: &Path,
        min_age_s: f64,
    ) -> Result<FramesCollected, QueueError> {
        let mut out = FramesCollected::default();
        for b in 0..=255u32 {
            let sub = format!("{b:02x}");
            let files = files_in(dir, &sub);
            if files.is_empty() {
                continue;
            }
            let upper = if b < 255 { format!("{:02x}", b + 1) } else { "g".into() };
            let named: std::collections::HashSet<String> = sqlx::query_as::<_, (String,)>(
                "SELECT DISTINCT checksum FROM frames WHERE in_file = 1 AND checksum >= $1 AND checksum < $2",
            )
            .bind(&sub)
            .bind(&upper)
            .fetch_all(&self.reader)
            .await
            .map_err(self.db())?
            .into_iter()
            .map(|(s,)| s)
            .collect();
            for (sum, path, age) in files {
                if named.contains(&sum) || age < min_age_s {
                    out.kept += 1;
                    continue;
                }
                match self.collect_one(&sum, &path, min_age_s).await? {
                    Some(bytes) => {
                        out.removed.0 += 1;
                        out.removed.1 += bytes;
                    }
                    None => out.kept += 1,
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_file_is_numpy_s_format_and_its_numbers_come_back_checked() {
        let data: Vec<u8> =
            [1.5f64, -0.0, f64::MIN_POSITIVE, 3.0, 4.0, 5.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        let file = npy(&data);
        assert_eq!(&file[..8], b"\x93NUMPY\x01\x00");
        let header_end = 10 + u16::from_le_bytes([file[8], file[9]]) as usize;
        assert_eq!(header_end % 64, 0, "the numbers start at a multiple of 64 bytes");
        assert_eq!(file[header_end - 1], b'\n');
        assert!(std::str::from_utf8(&file[10..header_end]).unwrap().contains("'shape': (2, 3)"));
        assert_eq!(numbers(&file).unwrap(), &data[..]);
        let dir = tempfile::tempdir().unwrap();
        let sum = checksum(&data);
        write(dir.path(), &sum, &data).unwrap();
        assert_eq!(read(dir.path(), &sum).unwrap(), data);
        // written again: the same file, touched, nothing else in the folder
        write(dir.path(), &sum, &data).unwrap();
        let names: Vec<_> =
            std::fs::read_dir(frame_path(dir.path(), &sum).parent().unwrap()).unwrap().collect();
        assert_eq!(names.len(), 1);
        // a changed digit, a cut file, a wrong header: each named
        let path = frame_path(dir.path(), &sum);
        let mut changed = file.clone();
        *changed.last_mut().unwrap() ^= 1;
        std::fs::write(&path, &changed).unwrap();
        assert!(read(dir.path(), &sum).unwrap_err().ends_with("checksum mismatch"));
        std::fs::write(&path, &file[..file.len() - 8]).unwrap();
        assert!(read(dir.path(), &sum).unwrap_err().contains("not the shape its header says"));
        std::fs::write(&path, b"not numpy").unwrap();
        assert!(read(dir.path(), &sum).unwrap_err().contains("not a NumPy file"));
        // a cut or changed file is written again whole, not trusted
        for bad in [&file[..file.len() - 8], &changed[..]] {
            std::fs::write(&path, bad).unwrap();
            write(dir.path(), &sum, &data).unwrap();
            assert_eq!(read(dir.path(), &sum).unwrap(), data);
        }
        std::fs::remove_file(&path).unwrap();
        assert!(read(dir.path(), &sum).unwrap_err().contains(&path.display().to_string()));
    }
}
