//! The runner in-process, with the injected clock: checkpoints at the intervals the clock
//! says, a graceful stop that releases and resumes bit-identically, a worker whose lease
//! is taken over mid-run recording nothing while the new holder resumes from its
//! checkpoint, the heartbeat renewing with the clock's time and noticing a lost lease, and
//! the results schema agreeing with the SQL views.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use queue::{AttemptOutcome, Claimant, Store};
use runner::heartbeat::{Heartbeat, Signals};
use runner::record::JobEnd;
use runner::worker::run_job;
use runner::{Clock, Context, Event, Events, ManualClock, SampleRecord, Silent, StoredResult, WorkerConfig};

/// One job, a few seconds of simulated time on a coarse mesh (well under a second of CPU).
const CAMPAIGN: &str = r#"
name = "unit"
[base.sheet]
n = 5
e_g = 8.0
[base.wall]
d0 = 1.5
[run]
t_end = 6.0
sample_dt = 0.5
integrator = "rkc"
tol = 1e-6
snapshot_dt = 2.0
"#;

const LEASE: f64 = 30.0;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap()
}

async fn fresh(dir: &tempfile::TempDir, name: &str, clock: &dyn Clock) -> Store {
    let store = Store::open(&dir.path().join(name)).await.unwrap();
    let c = sweep::Campaign::parse("unit.toml", CAMPAIGN).unwrap();
    runner::submit::submit(&store, "unit.toml", CAMPAIGN, &c, clock.now(), false).await.unwrap();
    store
}

fn context(
    store: &Store,
    clock: Arc<ManualClock>,
    events: Arc<dyn Events>,
    stop: Arc<AtomicBool>,
) -> Context {
    Context {
        store: store.clone(),
        config: WorkerConfig {
            workers: 1,
            threads_per_job: 1,
            campaign: None,
            lease_s: LEASE,
            // the clock ticks 1 s per reading and is read once per sample: a checkpoint
            // every third sample or so
            checkpoint_s: Some(2.5),
            batch_job: None,
            label_each: false,
        },
        clock,
        events,
        stop,
        code: Default::default(),
        stop_cause: Default::default(),
    }
}

/// Samples (idx, t, data), the result summary and the frames of the store's one job.
async fn physics(store: &Store) -> (Vec<(i64, f64, String)>, String, Vec<queue::FrameRow>) {
    let results = store.results(None, None).await.unwrap();
    assert_eq!(results.len(), 1);
    let job = results[0].job;
    let samples = store
        .samples(job)
        .await
        .unwrap()
        .into_iter()
        .map(|s| {
            // every value's bits, and the JSON of values without a column
            let bits: Vec<Option<u64>> = s.values.iter().map(|v| v.map(f64::to_bits)).collect();
            (s.idx, s.t, format!("{bits:?} {}", s.extra))
        })
        .collect();
    (samples, results[0].result.summary.clone(), store.frames(job).await.unwrap())
}

async fn uninterrupted(dir: &tempfile::TempDir) -> (Vec<(i64, f64, String)>, String, Vec<queue::FrameRow>) {
    let clock = Arc::new(ManualClock::new(1000.0, 1.0));
    let store = fresh(dir, "clean.db", clock.as_ref()).await;
    let report = runner::work(context(&store, clock, Arc::new(Silent), Arc::new(AtomicBool::new(false))))
        .await
        .unwrap();
    assert_eq!(report.done, 1);
    let clean = physics(&store).await;
    // frames at t = 0, 2, 4 and 6 (every snapshot_dt, and the last sample), each the
    // positions of its sample's time
    assert_eq!(clean.2.iter().map(|f| f.t).collect::<Vec<_>>(), [0.0, 2.0, 4.0, 6.0]);
    assert_eq!(clean.2.iter().map(|f| f.idx).collect::<Vec<_>>(), [0, 4, 8, 12]);
    let last: StoredResult = serde_json::from_str(&clean.1).unwrap();
    assert_eq!(clean.2[3].positions, last.final_positions, "the last frame is the final shape");
    assert_ne!(clean.2[0].positions, clean.2[1].positions);
    clean
}

/// Sets `stop` at the `k`-th checkpoint; counts checkpoints.
struct StopAt {
    k: usize,
    seen: AtomicUsize,
    stop: Arc<AtomicBool>,
    times: Mutex<Vec<f64>>,
}

impl Events for StopAt {
    fn on(&self, e: &Event) {
        if let Event::Checkpointed { t, .. } = e {
            self.times.lock().unwrap().push(*t);
            if self.seen.fetch_add(1, Ordering::SeqCst) + 1 == self.k {
                self.stop.store(true, Ordering::SeqCst);
            }
        }
    }
}

#[test]
fn a_graceful_stop_releases_and_the_resumed_job_is_bit_identical() {
    rt().block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let clean = uninterrupted(&dir).await;
        let clock = Arc::new(ManualClock::new(1000.0, 1.0));
        let store = fresh(&dir, "stopped.db", clock.as_ref()).await;
        // this store keeps its frames in files (queue::frames): the resumed attempt
        // rewrites the frames after its checkpoint, the same files
        let frames = dir.path().join("frames");
        store.set_frames_dir(Some(&frames)).await.unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let events = Arc::new(StopAt {
            k: 2,
            seen: AtomicUsize::new(0),
            stop: stop.clone(),
            times: Mutex::new(Vec::new()),
        });
        let report = runner::work(context(&store, clock.clone(), events.clone(), stop)).await.unwrap();
        assert_eq!((report.done, report.released), (0, 1), "{report:?}");
        // checkpoints came at the clock's interval: at least 2.5 clock seconds (readings)
        // apart, i.e. every third sample of 0.5
        let times = events.times.lock().unwrap().clone();
        assert_eq!(times, vec![1.0, 2.5], "checkpoint times");
        // the release used no attempt and kept the graceful checkpoint
        let job = store.select("unit").await.unwrap()[0];
        let attempts = store.attempts(job).await.unwrap();
        assert_eq!(attempts.len(), 1);
        assert_eq!(attempts[0].outcome, AttemptOutcome::Released);
        let (ck, _) = store.latest_checkpoint(job).await.unwrap();
        let stopped_at = ck.unwrap().t;
        assert!(stopped_at > 2.5 && stopped_at < 6.0, "graceful checkpoint at {stopped_at}");
        // resume: a fresh worker finishes it from there
        let report = runner::work(context(&store, clock, Arc::new(Silent), Arc::new(AtomicBool::new(false))))
            .await
            .unwrap();
        assert_eq!(report.done, 1);
        let attempts = store.attempts(job).await.unwrap();
        assert_eq!(attempts[1].resumed_from_t, Some(stopped_at));
        assert_eq!(physics(&store).await, clean, "stopped and resumed differs from uninterrupted");
        let home = store.frames_home().await.unwrap();
        assert_eq!((home.in_database.0, home.in_files), (0, (4, 4)), "{home:?}");
        // the cost is with the attempts: both did part of the work
        assert!(
            attempts.iter().all(|a| a.steps.unwrap_or(0) > 0 && a.evals.unwrap_or(0) > 0),
            "{attempts:?}"
        );
    });
}

/// At the first checkpoint, moves the clock past the lease and lets worker B claim the job.
struct TakeOver {
    store: Store,
    clock: Arc<ManualClock>,
    handle: tokio::runtime::Handle,
    claim: Mutex<Option<queue::Claim>>,
}

impl Events for TakeOver {
    fn on(&self, e: &Event) {
        if let Event::Checkpointed { .. } = e {
            let mut taken = self.claim.lock().unwrap();
            if taken.is_none() {
                self.clock.advance(2.0 * LEASE);
                let b = Claimant { worker: "B", host: "elsewhere", pid: 2 };
                let now = self.clock.now();
                *taken = self.handle.block_on(self.store.claim(&b, None, now, LEASE)).unwrap();
                assert!(taken.is_some(), "B could not take over the expired lease");
            }
        }
    }
}

#[test]
fn a_worker_whose_lease_is_taken_over_records_nothing_and_the_new_holder_resumes() {
    let rt = rt();
    rt.block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let clean = uninterrupted(&dir).await;
        let clock = Arc::new(ManualClock::new(1000.0, 1.0));
        let store = fresh(&dir, "taken.db", clock.as_ref()).await;
        let events = Arc::new(TakeOver {
            store: store.clone(),
            clock: clock.clone(),
            handle: tokio::runtime::Handle::current(),
            claim: Mutex::new(None),
        });
        let ctx = context(&store, clock.clone(), events.clone(), Arc::new(AtomicBool::new(false)));
        let a = Claimant { worker: "A", host: "here", pid: 1 };
        let claim_a = store.claim(&a, None, clock.now(), LEASE).await.unwrap().unwrap();
        // A runs on: its next checkpoint is fenced off, so it stops and writes nothing
        assert_eq!(run_job(&ctx, claim_a).await.unwrap(), JobEnd::LeaseLost);
        assert!(store.results(None, None).await.unwrap().is_empty(), "A recorded a result without its lease");
        // B resumes from A's checkpoint and completes
        let claim_b = events.claim.lock().unwrap().take().unwrap();
        // A had stored a checkpoint: its lost lease costs the job no attempt
        assert_eq!(claim_b.attempt_no, 1);
        let quiet = context(&store, clock, Arc::new(Silent), Arc::new(AtomicBool::new(false)));
        assert!(matches!(run_job(&quiet, claim_b).await.unwrap(), JobEnd::Done(_)));
        let attempts = store.attempts(store.select("unit").await.unwrap()[0]).await.unwrap();
        assert_eq!(
            attempts.iter().map(|a| a.outcome).collect::<Vec<_>>(),
            [AttemptOutcome::Lost, AttemptOutcome::Done]
        );
        assert!(attempts[1].resumed_from_t.is_some_and(|t| t > 0.0), "B started over: {attempts:?}");
        assert_eq!(physics(&store).await, clean, "taken over and resumed differs from uninterrupted");
    });
}

/// Extending a finished job to a later t_end resumes it from its newest checkpoint; its
/// samples and result are bit for bit those of the spec submitted with the later t_end,
/// and it keeps the identity it was submitted with.
#[test]
fn an_extended_job_equals_the_job_submitted_with_the_later_t_end() {
    use runner::extend::{extend, Which};
    rt().block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let longer = CAMPAIGN.replace("t_end = 6.0", "t_end = 9.0");
        let clock = Arc::new(ManualClock::new(1000.0, 1.0));
        let straight = Store::open(&dir.path().join("straight.db")).await.unwrap();
        let c9 = sweep::Campaign::parse("unit.toml", &longer).unwrap();
        runner::submit::submit(&straight, "unit.toml", &longer, &c9, clock.now(), false).await.unwrap();
        let quiet = |s: &Store, clock: &Arc<ManualClock>| {
            context(s, clock.clone(), Arc::new(Silent), Arc::new(AtomicBool::new(false)))
        };
        assert_eq!(runner::work(quiet(&straight, &clock)).await.unwrap().done, 1);

        let store = fresh(&dir, "extended.db", clock.as_ref()).await;
        assert_eq!(runner::work(quiet(&store, &clock)).await.unwrap().done, 1);
        // nothing is labelled undetermined yet: the default choice extends nothing
        assert!(extend(&store, "unit", 9.0, Which::Undetermined, clock.now()).await.unwrap().is_empty());
        // a t_end off the sample grid is refused before anything changes
        let e = extend(&store, "unit", 9.25, Which::All, clock.now()).await.unwrap_err().to_string();
        assert!(e.contains("sample_dt"), "{e}");
        let done = extend(&store, "unit", 9.0, Which::All, clock.now()).await.unwrap();
        assert_eq!(done.len(), 1);
        assert_eq!(done[0].from, 6.0);
        // every completed run ends with a checkpoint at its t_end: the extension computes
        // only t = 6..9
        assert_eq!(done[0].resumes_at, Some(6.0));
        assert!(store.results(None, None).await.unwrap().is_empty(), "the shorter result stays");
        assert_eq!(runner::work(quiet(&store, &clock)).await.unwrap().done, 1);
        let attempts = store.attempts(done[0].job).await.unwrap();
        assert_eq!(
            attempts.last().unwrap().resumed_from_t,
            Some(6.0),
            "not resumed from t_end: {attempts:?}"
        );
        assert_eq!(
            physics(&store).await,
            physics(&straight).await,
            "extended differs from submitted at t_end = 9"
        );
        // the campaign file as it was finds the job: nothing new, nothing to redo
        let c6 = sweep::Campaign::parse("unit.toml", CAMPAIGN).unwrap();
        let sub =
            runner::submit::submit(&store, "unit.toml", CAMPAIGN, &c6, clock.now(), false).await.unwrap();
        assert_eq!((sub.added, sub.existing), (0, 1));
        assert_eq!(runner::work(quiet(&store, &clock)).await.unwrap().done, 0);
        // extending again to the same t_end changes nothing
        assert!(extend(&store, "unit", 9.0, Which::All, clock.now()).await.unwrap().is_empty());
    });
}

/// Cancels the job at its first checkpoint.
struct CancelAtCheckpoint {
    store: Store,
    clock: Arc<ManualClock>,
    handle: tokio::runtime::Handle,
    events: Mutex<Vec<String>>,
}

impl Events for CancelAtCheckpoint {
    fn on(&self, e: &Event) {
        let mut seen = self.events.lock().unwrap();
        seen.push(format!("{e:?}"));
        if let Event::Checkpointed { .. } = e {
            if seen.iter().filter(|s| s.starts_with("Checkpointed")).count() == 1 {
                let n = self.handle.block_on(self.store.cancel("unit", self.clock.now())).unwrap();
                assert_eq!(n, 1);
            }
        }
    }
}

#[test]
fn a_job_cancelled_while_it_runs_ends_its_attempt_as_cancelled_and_a_retry_completes_it() {
    let rt = rt();
    rt.block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let clean = uninterrupted(&dir).await;
        let clock = Arc::new(ManualClock::new(1000.0, 1.0));
        let store = fresh(&dir, "cancel.db", clock.as_ref()).await;
        let events = Arc::new(CancelAtCheckpoint {
            store: store.clone(),
            clock: clock.clone(),
            handle: tokio::runtime::Handle::current(),
            events: Mutex::new(Vec::new()),
        });
        let ctx = context(&store, clock.clone(), events.clone(), Arc::new(AtomicBool::new(false)));
        let a = Claimant { worker: "A", host: "here", pid: 1 };
        let claim = store.claim(&a, None, clock.now(), LEASE).await.unwrap().unwrap();
        // the next checkpoint is fenced off: the worker stops and knows why
        assert_eq!(run_job(&ctx, claim).await.unwrap(), JobEnd::Cancelled);
        let seen = events.events.lock().unwrap().clone();
        assert!(seen.iter().any(|e| e.starts_with("Cancelled")), "{seen:?}");
        assert!(
            !seen.iter().any(|e| e.starts_with("LeaseLost")),
            "a cancel reported as a lost lease: {seen:?}"
        );
        let job = store.select("unit").await.unwrap()[0];
        let attempts = store.attempts(job).await.unwrap();
        assert_eq!(attempts.len(), 1);
        assert_eq!(attempts[0].outcome, AttemptOutcome::Cancelled);
        assert!(attempts[0].ended_at.is_some(), "{attempts:?}");
        assert!(attempts[0].wall_s.is_some(), "the cancelled attempt's cost was not kept: {attempts:?}");
        // retried, the job resumes from its checkpoint and completes; the cancelled attempt stays cancelled
        assert_eq!(store.retry("unit", clock.now()).await.unwrap(), 1);
        let claim = store.claim(&a, None, clock.now(), LEASE).await.unwrap().unwrap();
        let quiet = context(&store, clock, Arc::new(Silent), Arc::new(AtomicBool::new(false)));
        assert!(matches!(run_job(&quiet, claim).await.unwrap(), JobEnd::Done(_)));
        let attempts = store.attempts(job).await.unwrap();
        assert_eq!(
            attempts.iter().map(|a| a.outcome).collect::<Vec<_>>(),
            [AttemptOutcome::Cancelled, AttemptOutcome::Done]
        );
        assert_eq!(physics(&store).await, clean, "cancelled, retried and resumed differs from uninterrupted");
    });
}

#[test]
fn the_heartbeat_renews_with_the_clock_and_notices_a_lost_lease() {
    rt().block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let clock = Arc::new(ManualClock::new(5000.0, 0.0));
        let store = fresh(&dir, "hb.db", clock.as_ref()).await;
        let a = Claimant { worker: "A", host: "here", pid: 1 };
        let claim = store.claim(&a, None, clock.now(), 0.3).await.unwrap().unwrap();
        let signals = Signals::at(0.0);
        signals.set_progress(1.25);
        clock.advance(100.0);
        let hb = Heartbeat::start(
            store.clone(),
            claim.clone(),
            0.3,
            signals.clone(),
            clock.clone(),
            Arc::new(Silent),
        );
        // renewed from the injected clock (5100 + 0.3), with the progress reached: polled
        // (a deadline, not a guessed delay)
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        let st = loop {
            let st = store.status(None).await.unwrap();
            if st.running.first().is_some_and(|r| r.progress_t == 1.25) {
                break st;
            }
            assert!(std::time::Instant::now() < deadline, "the heartbeat never renewed the lease");
            tokio::time::sleep(Duration::from_millis(10)).await;
        };
        assert_eq!(st.running.len(), 1);
        assert!((st.running[0].lease_expires - 5100.3).abs() < 1e-9, "{:?}", st.running[0]);
        assert_eq!(st.running[0].progress_t, 1.25);
        assert!(!signals.is_lost());
        // another worker takes the job once the lease has expired: the heartbeat notices
        clock.advance(10.0);
        let b = Claimant { worker: "B", host: "elsewhere", pid: 2 };
        assert!(store.claim(&b, None, clock.now(), 0.3).await.unwrap().is_some());
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while !signals.is_lost() {
            assert!(std::time::Instant::now() < deadline, "the heartbeat did not notice the lost lease");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        drop(hb);
    });
}

/// The migrations' SQL: SQLite's (migrations/) and PostgreSQL's (migrations/postgres/).
fn migration_sql() -> Vec<String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../migrations");
    let mut out = Vec::new();
    for dir in [root.clone(), root.join("postgres")] {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_file() {
                out.push(std::fs::read_to_string(path).unwrap());
            }
        }
    }
    assert!(out.len() >= 7, "found {} migrations", out.len());
    out
}

/// Every JSON path the views read: SQLite's `json_extract(<alias>.<column>, '$.a.b')` and
/// PostgreSQL's `<alias>.<column>::jsonb #>> '{a,b}'` and `->> 'a'`.
fn view_paths() -> Vec<(String, String)> {
    let mut out = Vec::new();
    let column_of = |c: &str| c.rsplit('.').next().unwrap().trim().to_string();
    for sql in migration_sql() {
        for part in sql.split("json_extract(").skip(1) {
            let (column, rest) = part.split_once(',').unwrap();
            let path = rest.trim_start().trim_start_matches("'$.").split('\'').next().unwrap();
            out.push((column_of(column), path.to_string()));
        }
        for (k, part) in sql.split("::jsonb ").enumerate().skip(1) {
            let before = sql.split("::jsonb ").nth(k - 1).unwrap();
            let column = column_of(before.rsplit(|c: char| c.is_whitespace() || c == '(').next().unwrap());
            let path = if let Some(p) = part.strip_prefix("#>> '{") {
                p.split('}').next().unwrap().replace(',', ".")
            } else if let Some(p) = part.strip_prefix("->> '") {
                p.split('\'').next().unwrap().to_string()
            } else {
                panic!("a PostgreSQL view reads JSON in a way this test does not know: {part:.40}")
            };
            out.push((column, path));
        }
    }
    out
}

#[test]
fn every_json_path_the_sql_views_read_is_a_field_of_the_records() {
    // a wall run's records, every optional field present
    let spec = sweep::Campaign::parse("unit.toml", CAMPAIGN).unwrap().jobs[0].spec.clone();
    let mut sim =
        sheet_core::Simulation::new(sheet_core::Scene::new(spec, sheet_core::Exec::serial()).unwrap())
            .unwrap();
    let outcome = sim.run(&mut |_, _| true);
    let sample = serde_json::to_value(SampleRecord::of(sim.samples().last().unwrap())).unwrap();
    let result = StoredResult {
        result: runner::ResultRecord::of(&sim, &outcome),
        final_positions: sim.positions().to_vec(),
    };
    let summary = serde_json::to_value(&result).unwrap();
    let paths = view_paths();
    assert!(paths.len() >= 20, "found only {paths:?}");
    for (column, path) in &paths {
        let doc = match column.as_str() {
            "summary" => &summary,
            "data" => &sample,
            other => panic!("a view reads JSON from `{other}`: add its record to this test"),
        };
        let found = path.split('.').try_fold(doc, |v, k| v.get(k));
        assert!(
            found.is_some_and(|v| !v.is_null()),
            "a view reads `{column}` at $.{path}, which the records do not have"
        );
    }
    // the views read a result's numbers from result_values by their JSON paths
    let mut value_names = 0;
    for sql in migration_sql() {
        for part in sql.split("v.name = '").skip(1) {
            let path = part.split('\'').next().unwrap();
            let found = path.split('.').try_fold(&summary, |v, k| v.get(k));
            assert!(
                found.is_some_and(|v| v.is_number()),
                "a view reads result value `{path}`, which results do not have"
            );
            value_names += 1;
        }
    }
    assert!(value_names >= 8, "found {value_names} result values read by views");
    // the job_params view reads the swept parameters by the names sweep gives them
    let mut names = std::collections::BTreeSet::new();
    for sql in migration_sql() {
        for part in sql.split("p.name = '").skip(1) {
            names.insert(part.split('\'').next().unwrap().to_string());
        }
    }
    let axes: std::collections::BTreeSet<String> = sweep::axis::ALL.iter().map(|s| s.to_string()).collect();
    assert_eq!(names, axes, "the job_params view and sweep's axis names disagree");
    // a result stored by the settle before the records module (its cost inside, no
    // t_reached) still reads
    let old = r#"{"adaptive":{"evals":10},"effects":["membrane"],"evals":10,"final":null,"final_positions":[[0.0,1.0,2.0]],"outcome":{"status":"completed"},"stability":{"dt":null,"dt_limit":null,"dt_paper":0.0005,"spectral_radius":12.5},"status":"completed","steps":3}"#;
    let read = StoredResult::from_json(old, 7).unwrap();
    assert!(read.result.t_reached.is_nan() && read.final_positions.len() == 1);
    // and the records read back what they wrote
    let back = StoredResult::from_json(&result.to_json(), 1).unwrap();
    assert_eq!(back.result.final_sample, result.result.final_sample);
    assert!(
        SampleRecord::from_json("{\"t\": 1.0}", 1, 0).is_err(),
        "a missing key must be an error, not a NaN"
    );
}

/// `run.stop_when = "decided"`: a wall run ends once its label has held a classification
/// window's length; the result says so, its samples are the full run's up to there, a
/// worker stopped and resumed in between decides at the same sample, and `extend_decided`
/// continues it to the samples and result of the full run bit for bit.
#[test]
fn a_decided_run_ends_early_resumes_to_the_same_end_and_continues_to_the_full_run() {
    // n = 5 beside the vertical wall: it moves away and keeps moving (escaping), decided
    // well before t = 120
    let full_text = CAMPAIGN
        .replace("t_end = 6.0", "t_end = 120.0")
        .replace("sample_dt = 0.5", "sample_dt = 1.0")
        .replace("snapshot_dt = 2.0", "snapshot_dt = 0.0");
    let decided_text = full_text.replace("snapshot_dt = 0.0", "snapshot_dt = 0.0\nstop_when = \"decided\"");
    rt().block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let clock = Arc::new(ManualClock::new(1000.0, 1.0));
        let quiet = |s: &Store, clock: &Arc<ManualClock>, stop: Arc<AtomicBool>, events: Arc<dyn Events>| {
            context(s, clock.clone(), events, stop)
        };
        let open = |name: &'static str, text: String| {
            let (dir, clock) = (&dir, clock.clone());
            async move {
                let store = Store::open(&dir.path().join(name)).await.unwrap();
                let c = sweep::Campaign::parse("unit.toml", &text).unwrap();
                runner::submit::submit(&store, "unit.toml", &text, &c, clock.now(), false).await.unwrap();
                store
            }
        };
        let full = open("full.db", full_text.clone()).await;
        let none = || Arc::new(AtomicBool::new(false));
        assert_eq!(runner::work(quiet(&full, &clock, none(), Arc::new(Silent))).await.unwrap().done, 1);
        let (full_samples, full_result, _) = physics(&full).await;

        let early = open("early.db", decided_text.clone()).await;
        assert_eq!(runner::work(quiet(&early, &clock, none(), Arc::new(Silent))).await.unwrap().done, 1);
        let rows = early.results(None, None).await.unwrap();
        let r = &rows[0].result;
        assert_eq!(r.kind.as_deref(), Some("decided"), "{r:?}");
        assert!(r.t_reached < 100.0 && r.t_reached >= 20.0, "t_reached {}", r.t_reached);
        assert!(r.reason.as_deref().is_some_and(|w| w.contains("held")), "{r:?}");
        let (samples, _, _) = physics(&early).await;
        assert_eq!(samples.len() as f64, r.t_reached + 1.0);
        assert_eq!(samples[..], full_samples[..samples.len()], "not the full run's samples");

        // stopped at its second checkpoint and resumed: the same end, bit for bit
        let resumed = open("resumed.db", decided_text.clone()).await;
        let stop = none();
        let events = Arc::new(StopAt {
            k: 2,
            seen: AtomicUsize::new(0),
            stop: stop.clone(),
            times: Mutex::new(Vec::new()),
        });
        let report = runner::work(quiet(&resumed, &clock, stop, events)).await.unwrap();
        assert_eq!(report.released, 1, "{report:?}");
        assert_eq!(runner::work(quiet(&resumed, &clock, none(), Arc::new(Silent))).await.unwrap().done, 1);
        assert_eq!(physics(&resumed).await, physics(&early).await, "the resumed run decided elsewhere");

        // continued to its t_end: the full run
        let done = runner::extend::extend_decided(&early, "unit", None, clock.now()).await.unwrap();
        assert_eq!(done.len(), 1);
        assert_eq!(runner::work(quiet(&early, &clock, none(), Arc::new(Silent))).await.unwrap().done, 1);
        let (samples, result, _) = physics(&early).await;
        assert_eq!((samples, result), (full_samples, full_result), "continued differs from the full run");
        assert!(early.results(None, None).await.unwrap()[0].result.kind.is_none());
        // nothing decided is left to continue
        assert!(runner::extend::extend_decided(&early, "unit", None, clock.now()).await.unwrap().is_empty());
    });
}

/// Stops its workers at the first checkpoint after a first pass was found in doubt.
struct StopInSecondPass {
    confirming: AtomicBool,
    stop: Arc<AtomicBool>,
}

impl Events for StopInSecondPass {
    fn on(&self, e: &Event) {
        match e {
            Event::Confirming { .. } => self.confirming.store(true, Ordering::SeqCst),
            Event::Checkpointed { .. } if self.confirming.load(Ordering::SeqCst) => {
                self.stop.store(true, Ordering::SeqCst)
            }
            _ => {}
        }
    }
}

/// `run.confirm`: a wall run whose label is in doubt runs again from t = 0 at the tighter
/// tolerance; its samples, frames and result are those of the same scene submitted at that
/// tolerance, bit for bit; its spec records the first pass (and asks for no second
/// confirmation); a worker stopped in the second pass resumes it to the same end; and a
/// label not in doubt is kept at the first pass's tolerance.
#[test]
fn a_label_in_doubt_runs_again_at_the_tighter_tolerance_as_a_run_at_it_would() {
    // n = 5 beside the vertical wall, escaping, decided well before t = 120
    let direct_text = CAMPAIGN
        .replace("t_end = 6.0", "t_end = 120.0")
        .replace("sample_dt = 0.5", "sample_dt = 1.0")
        .replace("snapshot_dt = 2.0", "snapshot_dt = 5.0\nstop_when = \"decided\"");
    let loose = direct_text.replace("tol = 1e-6", "tol = 1e-4");
    // every label lies within a factor 1e6 of its thresholds: in doubt
    let doubt_text = format!("{loose}confirm = {{ tol = 1e-6, within = 1e6 }}\n");
    // a factor 1: only an undetermined label is in doubt
    let sure_text = format!("{loose}confirm = {{ tol = 1e-6, within = 1.0 }}\n");
    rt().block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let clock = Arc::new(ManualClock::new(1000.0, 1.0));
        let open = |name: &'static str, text: String| {
            let (dir, clock) = (&dir, clock.clone());
            async move {
                let store = Store::open(&dir.path().join(name)).await.unwrap();
                let c = sweep::Campaign::parse("unit.toml", &text).unwrap();
                runner::submit::submit(&store, "unit.toml", &text, &c, clock.now(), false).await.unwrap();
                store
            }
        };
        let none = || Arc::new(AtomicBool::new(false));
        let work = |s: &Store, stop: Arc<AtomicBool>, events: Arc<dyn Events>| {
            runner::work(context(s, clock.clone(), events, stop))
        };
        let direct = open("direct.db", direct_text.clone()).await;
        assert_eq!(work(&direct, none(), Arc::new(Silent)).await.unwrap().done, 1);
        let want = physics(&direct).await;
        assert!(!want.2.is_empty(), "the run keeps frames");

        let doubt = open("doubt.db", doubt_text.clone()).await;
        let report = work(&doubt, none(), Arc::new(Silent)).await.unwrap();
        assert_eq!((report.done, report.confirming), (1, 1), "{report:?}");
        assert_eq!(physics(&doubt).await, want, "the confirmed run is not the run at the tighter tolerance");
        let job = doubt.results(None, None).await.unwrap()[0].job;
        let spec = doubt.job_spec(job).await.unwrap();
        let first = runner::confirm::first_pass_of(&spec).expect("the spec records the first pass");
        assert_eq!(
            (first.tol, first.confirm.tol, first.label.as_str()),
            (1e-4, 1e-6, "escaping"),
            "{first:?}"
        );
        assert!(first.margin.is_some_and(|m| m > 0.0 && m < 1e6f64.ln()), "{first:?}");
        assert!(first.t_reached > 20.0 && first.t_reached < 120.0, "{first:?}");
        assert_eq!(runner::confirm::confirm_of(&spec).unwrap(), None, "confirmed twice");
        assert_eq!(runner::records::spec_of(&spec).unwrap().run.tol, 1e-6);
        let attempts = doubt.attempts(job).await.unwrap();
        assert_eq!(attempts.iter().map(|a| a.outcome).collect::<Vec<_>>(), [AttemptOutcome::Done; 2]);
        // the first pass's cost is kept with its attempt: fewer steps than the second's
        assert!(attempts[0].steps.unwrap() < attempts[1].steps.unwrap(), "{attempts:?}");

        // stopped at a checkpoint of the second pass and resumed: the same end
        let stopped = open("stopped.db", doubt_text.clone()).await;
        let stop = none();
        let events = Arc::new(StopInSecondPass { confirming: AtomicBool::new(false), stop: stop.clone() });
        let report = work(&stopped, stop, events).await.unwrap();
        assert_eq!((report.done, report.confirming, report.released), (0, 1, 1), "{report:?}");
        assert_eq!(work(&stopped, none(), Arc::new(Silent)).await.unwrap().done, 1);
        assert_eq!(physics(&stopped).await, want, "the resumed second pass differs");

        // not in doubt: kept at the first pass's tolerance, its spec unchanged
        let sure = open("sure.db", sure_text.clone()).await;
        let report = work(&sure, none(), Arc::new(Silent)).await.unwrap();
        assert_eq!((report.done, report.confirming), (1, 0), "{report:?}");
        let job = sure.results(None, None).await.unwrap()[0].job;
        let spec = sure.job_spec(job).await.unwrap();
        assert_eq!(
            runner::confirm::confirm_of(&spec).unwrap(),
            Some(sweep::Confirm { tol: 1e-6, within: 1.0 })
        );
        assert!(runner::confirm::first_pass_of(&spec).is_none());
        assert_ne!(physics(&sure).await.0, want.0, "the first pass's samples are not the tighter run's");
    });
}

/// Every column of a sample has a typed column in the store (none falls back to the row's
/// JSON), and a stored row reads back as the record it was made from.
#[test]
fn every_sample_column_has_a_typed_column_in_the_store() {
    rt().block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("cols.db")).await.unwrap();
        let mut have: Vec<&str> = store.sample_columns().iter().map(|s| s.as_str()).collect();
        let mut want: Vec<&str> = SampleRecord::NAMES.iter().copied().filter(|n| *n != "t").collect();
        have.sort_unstable();
        want.sort_unstable();
        assert_eq!(have, want, "the samples table's REAL columns and the sample record's fields differ");
        let spec = sweep::Campaign::parse("unit.toml", CAMPAIGN).unwrap().jobs[0].spec.clone();
        let mut sim =
            sheet_core::Simulation::new(sheet_core::Scene::new(spec, sheet_core::Exec::serial()).unwrap())
                .unwrap();
        sim.run(&mut |_, _| true);
        let rec = SampleRecord::of(sim.samples().last().unwrap());
        let row = rec.to_row(3, store.sample_columns(), None);
        assert_eq!(row.extra, "{}");
        assert_eq!(SampleRecord::from_row(&row, store.sample_columns(), 1).unwrap(), rec);
        // a store without some column keeps its value in the row's JSON, and reads it back
        let fewer: Vec<String> = store.sample_columns().iter().filter(|c| *c != "b").cloned().collect();
        let row = rec.to_row(3, &fewer, None);
        assert!(row.extra.contains("\"b\""), "{}", row.extra);
        assert_eq!(SampleRecord::from_row(&row, &fewer, 1).unwrap(), rec);
        store.close().await;
    });
}
