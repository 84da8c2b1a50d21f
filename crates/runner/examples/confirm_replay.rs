//! What `run.confirm = { within = F }` would confirm in a finished campaign: each wall
//! run's label from its stored samples (this classifier's), its margin
//! (`classify::wall_margin`) and whether it is in doubt; with a reference campaign (the
//! same points run at the tighter tolerance), whether every label that differs from the
//! reference's is among those in doubt:
//! `cargo run --release -p runner --example confirm_replay -- DB CAMPAIGN F [REF_DB REF_CAMPAIGN]`.
//! Runs already confirmed (their spec records the first pass) are counted as in doubt.
//! Nothing is written.

use std::collections::BTreeMap;

use runner::confirm::{first_pass_of, in_doubt};
use runner::label::{label_of, numerical_of, samples_of};
use runner::records::{spec_of, StoredResult};

/// A point's key: its swept parameters' bits.
fn key(params: &BTreeMap<String, f64>) -> Vec<(String, u64)> {
    params.iter().map(|(n, v)| (n.clone(), v.to_bits())).collect()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (db, campaign) = (&args[1], &args[2]);
    let within: f64 = args[3].parse().expect("F: a factor");
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let open = |p: &str| {
            let p = std::path::PathBuf::from(p);
            async move { queue::Store::open_read_only(&p).await.unwrap() }
        };
        let store = open(db).await;
        let mut reference = BTreeMap::new();
        if let (Some(rdb), Some(rc)) = (args.get(4), args.get(5)) {
            let rs = open(rdb).await;
            for row in rs.results(Some(rc), None).await.unwrap() {
                let samples = samples_of(&rs, row.job).await.unwrap();
                let stored = StoredResult::from_json(&row.result.summary, row.job).unwrap();
                reference.insert(key(&row.params), label_of(&row, &stored, &samples).unwrap().label);
            }
        }
        let (mut runs, mut doubt, mut differ, mut missed) = (0, 0, 0, 0);
        for row in &store.results(Some(campaign), None).await.unwrap() {
            let spec = spec_of(&row.spec).unwrap();
            if spec.wall.is_none() {
                continue;
            }
            runs += 1;
            let samples = samples_of(&store, row.job).await.unwrap();
            let stored = StoredResult::from_json(&row.result.summary, row.job).unwrap();
            let label = label_of(row, &stored, &samples).unwrap().label;
            let confirm = sweep::Confirm { tol: 0.0, within };
            let numerical = numerical_of(&row.result);
            let found = match first_pass_of(&row.spec) {
                Some(first) => Some((first.label, first.margin, "confirmed already")),
                None => in_doubt(&spec, &confirm, &samples, numerical, row.result.t_reached, row.job)
                    .unwrap()
                    .map(|f| (f.label, f.margin, "in doubt")),
            };
            let reference = reference.get(&key(&row.params));
            let differs = reference.is_some_and(|r| *r != label);
            if let Some((first, margin, what)) = &found {
                doubt += 1;
                println!(
                    "job {} {:?}: {first} {what} (margin {}){}",
                    row.job,
                    row.params,
                    margin.map_or("none".into(), |m| format!("{m:.3}, a factor {:.3}", m.exp())),
                    reference.map_or(String::new(), |r| format!("; reference {}", r.as_str()))
                );
            }
            if differs {
                differ += 1;
                if found.is_none() {
                    missed += 1;
                    println!(
                        "job {} {:?}: {} NOT in doubt, the reference {}",
                        row.job,
                        row.params,
                        label.as_str(),
                        reference.map_or("?", |r| r.as_str())
                    );
                }
            }
        }
        println!(
            "{runs} wall runs: {doubt} in doubt at a factor {within}; {differ} labels differ from the reference, {missed} of them not in doubt"
        );
    });
}
