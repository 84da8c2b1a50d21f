//! Typed values (issue 26): a database written by the version before them (samples,
//! results and labels as JSON text) is upgraded when a writer opens it, and every value
//! read back, through the store and through the SQL views, has the bits it was written
//! from, on both backends. The values are chosen as a simulation's are (every magnitude,
//! 17 significant digits); SQLite's own text-to-float conversion, which the old views
//! used, misses some of them by one unit in the last place.

mod pg;

use std::path::{Path, PathBuf};

use queue::{Backend, Store};
use sqlx::Row;

/// The observables of the version before typed values, in its JSON keys.
const KEYS: [&str; 9] = ["b", "com_x", "d", "drift", "min_wall_gap", "n_x", "phi_deg", "v_sed", "e_gravity"];
const SAMPLES: i64 = 3000;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap()
}

/// A deterministic value of every magnitude from 1e-9 to 1e3, both signs, full precision.
fn value(k: u64) -> f64 {
    let mut x = k.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 29;
    let unit = (x >> 11) as f64 / (1u64 << 53) as f64; // [0, 1)
    let mag = 10f64.powf(-9.0 + 12.0 * ((x & 0x7ff) as f64 / 2048.0));
    if x & 1 == 0 {
        unit * mag
    } else {
        -unit * mag
    }
}

fn sample_value(idx: i64, key: usize) -> f64 {
    value((idx as u64) * 16 + key as u64)
}

/// A database at the schema before typed values, holding one finished job as that version
/// wrote it: its samples' observables, its result's final sample and its label's metrics
/// as JSON text.
async fn old_database(backend: Backend, target: &str) {
    sqlx::any::install_default_drivers();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../migrations");
    let (src, last, url) = match backend {
        Backend::Sqlite => (root.clone(), 8, format!("sqlite://{target}?mode=rwc")),
        Backend::Postgres => (root.join("postgres"), 2, target.to_string()),
    };
    let dir = tempfile::tempdir().unwrap();
    for e in std::fs::read_dir(&src).unwrap() {
        let p = e.unwrap().path();
        let version: i64 = p.file_name().unwrap().to_str().unwrap()[..4].parse().unwrap_or(i64::MAX);
        if p.is_file() && version <= last {
            std::fs::copy(&p, dir.path().join(p.file_name().unwrap())).unwrap();
        }
    }
    let pool = sqlx::AnyPool::connect(&url).await.unwrap();
    sqlx::migrate::Migrator::new(dir.path()).await.unwrap().run(&pool).await.unwrap();
    for sql in [
        "INSERT INTO campaigns (id, name, file, definition, checkpoint_interval_s, created_at, updated_at)
         VALUES (1, 'old', 'old.toml', 'text', 60, 0, 0)",
        "INSERT INTO jobs (id, hash, spec, state, max_attempts, t_end, created_at, updated_at, attempts_allowed)
         VALUES (1, 'h1', '{}', 'done', 3, 300, 0, 0, 3)",
        "INSERT INTO memberships (campaign_id, job_id, seq) VALUES (1, 1, 0)",
        "INSERT INTO params (job_id, name, value) VALUES (1, 'e_g', 40), (1, 'alpha_deg', 30), (1, 'd0', 1.5), (1, 'phi_deg', 90)",
        "INSERT INTO attempts (id, job_id, token, worker, host, pid, started_at, heartbeat_at, outcome)
         VALUES (1, 1, 1, 'w', 'h', 1, 0, 0, 'done')",
    ] {
        sqlx::query(sql).execute(&pool).await.unwrap();
    }
    let mut tx = pool.begin().await.unwrap();
    for idx in 0..SAMPLES {
        let mut obj = serde_json::Map::new();
        obj.insert("t".into(), serde_json::json!(idx as f64 * 0.1));
        for (k, key) in KEYS.iter().enumerate() {
            obj.insert(key.to_string(), serde_json::json!(sample_value(idx, k)));
        }
        sqlx::query("INSERT INTO samples (job_id, idx, t, data) VALUES (1, $1, $2, $3)")
            .bind(idx)
            .bind(idx as f64 * 0.1)
            .bind(serde_json::Value::Object(obj).to_string())
            .execute(&mut *tx)
            .await
            .unwrap();
    }
    tx.commit().await.unwrap();
    let summary = serde_json::json!({"final": {"d": value(1), "v_sed": value(2), "b": value(3), "drift": value(4)},
        "final_positions": [[0.0, 1.0, 2.0]], "effects": ["membrane"], "t_reached": 300.0});
    sqlx::query("INSERT INTO results (job_id, attempt_id, status, t_reached, summary, created_at) VALUES (1, 1, 'completed', 300, $1, 0)")
        .bind(summary.to_string())
        .execute(&pool)
        .await
        .unwrap();
    let metrics = serde_json::json!({"d_s": value(5), "k": null, "reason": "SLIDE"});
    sqlx::query("INSERT INTO labels (job_id, classifier_version, label, metrics, created_at) VALUES (1, 3, 'sliding', $1, 0)")
        .bind(metrics.to_string())
        .execute(&pool)
        .await
        .unwrap();
    pool.close().await;
}

/// (idx, key, the view's value) of every sample value the series view returns, and how
/// many differ from the bits written.
async fn view_misses(url: &str, keys: &[&str]) -> (usize, usize) {
    let pool = sqlx::AnyPool::connect(url).await.unwrap();
    let cols = keys.join(", ");
    let rows = sqlx::query(&format!("SELECT idx, {cols} FROM series WHERE job_id = 1 ORDER BY idx"))
        .fetch_all(&pool)
        .await
        .unwrap();
    let mut seen = 0;
    let mut missed = 0;
    for r in &rows {
        let idx: i64 = r.get(0);
        for (k, key) in keys.iter().enumerate() {
            let want = sample_value(idx, KEYS.iter().position(|x| x == key).unwrap());
            let got: f64 = r.get(k + 1);
            seen += 1;
            missed += usize::from(got.to_bits() != want.to_bits());
        }
    }
    pool.close().await;
    (seen, missed)
}

async fn upgraded_database_reads_back_the_bits(backend: Backend, target: PathBuf) {
    let t = target.display().to_string();
    old_database(backend, &t).await;
    let url = match backend {
        Backend::Sqlite => format!("sqlite://{t}"),
        Backend::Postgres => t.clone(),
    };
    // the old views read the JSON through the database's text-to-float conversion
    let view_keys = ["d", "v_sed", "b", "drift", "phi_deg", "min_wall_gap"];
    let (seen, before) = view_misses(&url, &view_keys).await;
    assert_eq!(seen, SAMPLES as usize * view_keys.len());
    // a reader refuses the old database, naming what upgrades it
    let err = Store::open_read_only(&target).await.err().expect("an old schema is refused by a reader");
    assert!(err.to_string().contains("upgrades it"), "{err}");
    // a writer's open upgrades it
    let store = Store::open(&target).await.unwrap();
    let columns = store.sample_columns().to_vec();
    for key in KEYS {
        assert!(columns.iter().any(|c| c == key), "no column {key} in {columns:?}");
    }
    let rows = store.samples(1).await.unwrap();
    assert_eq!(rows.len(), SAMPLES as usize);
    let mut differ = 0;
    for r in &rows {
        assert_eq!(r.extra, "{}", "sample {} kept JSON", r.idx);
        for (k, key) in KEYS.iter().enumerate() {
            let i = columns.iter().position(|c| c == key).unwrap();
            let got = r.values[i].expect("a stored value");
            differ += usize::from(got.to_bits() != sample_value(r.idx, k).to_bits());
        }
        assert_eq!(r.t.to_bits(), (r.idx as f64 * 0.1).to_bits());
    }
    assert_eq!(differ, 0, "values read through the store differ from the bits written");
    // the new views return the written bits, every one
    let (_, after) = view_misses(&url, &KEYS).await;
    assert_eq!(after, 0, "the typed series view differs from the bits written ({before} did before)");
    if backend == Backend::Sqlite {
        // the bundled SQLite's conversion misses these values (the test can fail)
        assert!(
            before > 0,
            "the old view read every value exactly: the values no longer probe the conversion"
        );
    }
    eprintln!("{backend:?}: the old series view missed {before} of {seen} values; the typed one 0");
    let pool = sqlx::AnyPool::connect(&url).await.unwrap();
    let r = sqlx::query("SELECT d_end, v_sed_end, b_end, drift_end, e_g FROM finished")
        .fetch_one(&pool)
        .await
        .unwrap();
    for (k, want) in [value(1), value(2), value(3), value(4)].into_iter().enumerate() {
        assert_eq!(r.get::<f64, _>(k).to_bits(), want.to_bits(), "finished column {k}");
    }
    assert_eq!(r.get::<f64, _>(4), 40.0);
    let got: f64 = sqlx::query_scalar("SELECT value FROM label_values WHERE job_id = 1 AND name = 'd_s'")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(got.to_bits(), value(5).to_bits());
    let k: Option<f64> = sqlx::query_scalar("SELECT value FROM label_values WHERE job_id = 1 AND name = 'k'")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(k, None, "a null metric is NULL");
    // positions (an array) are not values; text neither
    let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM result_values WHERE job_id = 1")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(n, 5, "final.d, final.v_sed, final.b, final.drift, t_reached");
    // the series view filters by parameter and time
    let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM series WHERE e_g = 40 AND t > 290")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(n, (0..SAMPLES).filter(|&i| i as f64 * 0.1 > 290.0).count() as i64);
    pool.close().await;
    store.close().await;
    // and a reader now opens it; a second writer's open has nothing to do
    Store::open_read_only(&target).await.unwrap().close().await;
    Store::open(&target).await.unwrap().close().await;
}

#[test]
fn an_old_sqlite_database_upgrades_to_typed_values_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    rt().block_on(upgraded_database_reads_back_the_bits(Backend::Sqlite, dir.path().join("old.db")));
}

#[test]
fn an_old_postgres_database_upgrades_to_typed_values_bit_for_bit() {
    rt().block_on(async {
        if let Some(url) = pg::fresh_database().await {
            upgraded_database_reads_back_the_bits(Backend::Postgres, PathBuf::from(url)).await;
        }
    });
}
