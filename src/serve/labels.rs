//! The phase diagram's cells and labels as the server keeps them between requests: the
//! parameters read once per campaign, the labels read whole once and then only those
//! stored since ([`LabelCache`]), and the warm-up that reads them as the server starts.

use super::{App, Failure};

/// Reads every campaign's diagram cells and labels once, in the background as the server
/// starts, so that a campaign's first page does not have to (1.3 s at 10^5 jobs against
/// 0.5-0.7 s for the pages after it); a failure is left to the pages, which read again.
pub(crate) async fn warm(app: std::sync::Arc<App>) {
    let Ok(all) = app.store.progress(None).await else { return };
    for c in all {
        if cells_of(&app, c.id).await.is_err() {
            return;
        }
    }
}

/// A campaign's diagram cells with their newest labels: the parameters read once (again
/// when the campaign's job count changed), the labels from [`LabelCache`].
pub(super) async fn cells_of(app: &App, id: i64) -> Result<Vec<queue::Cell>, Failure> {
    let members = app.store.member_count(id).await?;
    let base = {
        let mut cache = app.cells.lock().await;
        match cache.get(&id) {
            Some((n, cells)) if *n == members => cells.clone(),
            _ => {
                let cells = std::sync::Arc::new(app.store.cells(id, &super::svg::AXES).await?);
                cache.insert(id, (members, cells.clone()));
                cells
            }
        }
    };
    let mut cells: Vec<queue::Cell> = base.as_ref().clone();
    // the campaign's own slot, locked while its labels are read (the map of slots only to
    // find it: other campaigns' pages do not wait); a failed read leaves it empty
    let slot = app.labels.lock().await.entry(id).or_default().clone();
    let mut held = slot.lock().await;
    let known = match held.take() {
        Some(c) => c.refreshed(&app.store, id).await?,
        None => LabelCache::read(&app.store, id).await?,
    };
    for c in &mut cells {
        c.label = known.by_job.get(&c.job).map(|(_, l)| l.clone());
    }
    *held = Some(known);
    Ok(cells)
}

/// A campaign's labels as the dashboard last read them: each labelled job's newest
/// (classifier version, label), the newest time a label was stored, and when they were
/// last read whole. A request reads only the labels stored since (10^5 labels a request
/// took 0.4 s of a campaign page on SQLite), from [`LABEL_OVERLAP_S`] before the newest
/// seen (a writer whose clock is behind); and reads them whole again when the campaign's
/// count of labelled jobs, read in the same snapshot, is not the count it holds (a label
/// removed by `settle retry`, or one stored further back), and every [`LABELS_WHOLE_S`].
#[derive(Debug, Clone)]
pub(crate) struct LabelCache {
    by_job: std::collections::HashMap<i64, (i64, String)>,
    newest: f64,
    whole_at: std::time::Instant,
}

/// How far before the newest label seen a request looks again, seconds: a label's time is
/// taken before its transaction waits for the write lock (SQLite's busy timeout is 30 s) or
/// at its start (PostgreSQL's now()), so one stored later may carry an earlier time. A label
/// stored with a time further back that replaces one (a merge of shards keeps the shard's
/// times; a writer whose clock is behind) changes no count and is seen at the next whole
/// read, [`LABELS_WHOLE_S`] at most; a writer whose clock is ahead makes every request that
/// finds new labels read them whole (correct, as slow as before the cache).
const LABEL_OVERLAP_S: f64 = 30.0;

/// How often a campaign's labels are read whole, whatever the counts say (a whole read costs
/// a page about 0.3-0.5 s at 10^5 labels; what it guards against is a label stored with a
/// time more than [`LABEL_OVERLAP_S`] before the newest and no change in the count).
const LABELS_WHOLE_S: std::time::Duration = std::time::Duration::from_secs(300);

impl LabelCache {
    /// Every label of the campaign.
    async fn read(store: &queue::Store, id: i64) -> Result<LabelCache, Failure> {
        let (stamps, _) = store.labels_of(id, None).await?;
        let mut c = LabelCache {
            by_job: Default::default(),
            newest: f64::NEG_INFINITY,
            whole_at: std::time::Instant::now(),
        };
        c.add(stamps);
        Ok(c)
    }

    /// The labels stored since the newest seen added, or all read again (see above).
    async fn refreshed(mut self, store: &queue::Store, id: i64) -> Result<LabelCache, Failure> {
        if self.whole_at.elapsed() >= LABELS_WHOLE_S {
            return Self::read(store, id).await;
        }
        let (stamps, labelled) = store.labels_of(id, Some(self.newest - LABEL_OVERLAP_S)).await?;
        self.add(stamps);
        if self.by_job.len() as i64 != labelled {
            return Self::read(store, id).await;
        }
        Ok(self)
    }

    /// Keeps each job's label of the highest classifier version (the later of two of one
    /// version: stamps come in job and version order, a stored label replaced in place).
    fn add(&mut self, stamps: Vec<queue::LabelStamp>) {
        for s in stamps {
            self.newest = self.newest.max(s.stored_at);
            match self.by_job.get(&s.job) {
                Some((v, _)) if *v > s.version => {}
                _ => {
                    self.by_job.insert(s.job, (s.version, s.label));
                }
            }
        }
    }
}
