//! `settle frames`: where a store's frames live (in the database, or in content-addressed
//! NumPy files in a folder beside it: queue::frames), moved from one to the other, and
//! the files no frame names removed.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use queue::{Backend, FramesMoved, Store};

use crate::db::{open_existing, runtime};

/// Where frames are kept.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Home {
    /// Content-addressed NumPy files in a folder (--dir).
    Files,
    /// The database's frames table.
    Database,
}

/// `settle frames`.
#[derive(clap::Args)]
pub struct FramesArgs {
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Keep the store's frames in files or in the database from now on; the frames stored
    /// already are moved (workers may be running: each new frame goes where the setting
    /// says when its checkpoint is written).
    #[arg(long, value_enum)]
    pub to: Option<Home>,
    /// The frames folder of `--to files`, at a path every worker of the store reaches
    /// (default: beside an SQLite store, its file's name with `.frames`); with `--gc`
    /// alone, a folder to collect that the store no longer names.
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// Remove the files of the frames folder that no frame names (left by retried or
    /// resumed attempts), once an hour old.
    #[arg(long)]
    pub gc: bool,
}

pub fn run(args: FramesArgs) -> Result<ExitCode> {
    if args.dir.is_some() && args.to != Some(Home::Files) && !args.gc {
        bail!("--dir names the folder of `--to files` or of `--gc`");
    }
    runtime()?.block_on(async {
        let store = open_existing(&args.db).await?;
        let mut damaged = Vec::new();
        match args.to {
            Some(Home::Files) => {
                let dir = folder(&store, &args.db, args.dir.as_deref())?;
                store.set_frames_dir(Some(&dir)).await?;
                let moved = store.move_frames_to_files(&dir).await?;
                said(&moved, &format!("into files in {}", dir.display()));
                damaged = moved.damaged;
            }
            Some(Home::Database) => {
                let home = store.frames_home().await?;
                match home.dir {
                    Some(dir) => {
                        damaged = to_database(&store, &dir).await?;
                    }
                    None if home.in_files.0 == 0 => println!("the frames are in the database already"),
                    None => {
                        bail!("{} frames are in files but the store names no frames folder", home.in_files.0)
                    }
                }
            }
            None => {}
        }
        if args.gc {
            // the folder named, or one given (a folder the store named before)
            let named = store.frames_dir().await?;
            let dir = match (args.dir.clone(), named) {
                (Some(given), Some(named)) if std::fs::canonicalize(&given).ok() != Some(named.clone()) => bail!(
                    "--dir {}: the store names another frames folder ({}); collecting a folder the store does not own would remove another store's files",
                    given.display(),
                    named.display()
                ),
                (_, Some(named)) => named,
                (Some(given), None) => given,
                (None, None) => bail!("the store names no frames folder: give the folder to collect with --dir"),
            };
            let gc = store.collect_frame_files(&dir, queue::GC_AGE_S).await?;
            println!(
                "{} files no frame names removed ({:.1} MB), {} kept, in {}",
                gc.removed.0,
                gc.removed.1 as f64 / 1e6,
                gc.kept,
                dir.display()
            );
        }
        let home = store.frames_home().await?;
        store.close().await;
        let (n, bytes) = home.in_database;
        let (f, files) = home.in_files;
        println!(
            "frames: {n} in the database ({:.1} MB), {f} in {files} files; new frames go {}",
            bytes as f64 / 1e6,
            home.dir.map_or("into the database".into(), |d| format!("to {}", d.display()))
        );
        for d in &damaged {
            eprintln!("left where it was: {d}");
        }
        Ok(if damaged.is_empty() { ExitCode::SUCCESS } else { ExitCode::from(4) })
    })
}

/// `--to database`: the frames moved while the store still names `dir` (workers may be
/// writing files), then the folder forgotten and the frames written meanwhile moved too;
/// a frame that cannot be read from its file keeps the folder named (new frames still
/// go there) until it is mended, as the message says.
async fn to_database(store: &Store, dir: &Path) -> Result<Vec<String>> {
    let mut moved = store.move_frames_to_database(dir).await?;
    if moved.damaged.is_empty() {
        // the folder forgotten once no frame is in it (refused while a worker that had
        // not seen this yet stored some there: moved, and tried again)
        let mut tries = 0;
        while let Err(e) = store.set_frames_dir(None).await {
            tries += 1;
            if tries == 5 {
                return Err(e.into());
            }
            let again = store.move_frames_to_database(dir).await?;
            moved = FramesMoved { moved: moved.moved + again.moved, ..again };
        }
    } else {
        println!(
            "the store still names {} (new frames go there) while {} frames cannot be read from their files",
            dir.display(),
            moved.damaged.len()
        );
    }
    said(&moved, &format!("from {} into the database", dir.display()));
    Ok(moved.damaged)
}

/// The frames folder of `--to files`: `dir` made absolute, or beside an SQLite file.
fn folder(store: &Store, db: &Path, dir: Option<&Path>) -> Result<PathBuf> {
    let dir = match (dir, store.backend()) {
        (Some(d), _) => d.to_path_buf(),
        (None, Backend::Sqlite) => {
            let mut name = db.as_os_str().to_owned();
            name.push(".frames");
            PathBuf::from(name)
        }
        (None, Backend::Postgres) => {
            bail!("--dir: a PostgreSQL store's frames folder must be named (a path every worker's host reaches)")
        }
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::canonicalize(&dir).with_context(|| format!("cannot resolve {}", dir.display()))
}

fn said(m: &FramesMoved, what: &str) {
    println!("{} frames moved {what}", m.moved);
    if m.left > 0 {
        println!(
            "{} frames were written meanwhile where the setting said before: run this again to move them",
            m.left
        );
    }
}
