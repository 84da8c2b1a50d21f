//! `CampaignView`: a campaign read once.

use std::collections::BTreeMap;

use classify::CLASSIFIER_VERSION;
use queue::{JobBrief, ResultRow, Store, StoredCampaign};
use runner::{SampleRecord, StoredResult};

use crate::error::StudyError;
use crate::labels::Labelled;

/// A finished job's result: the stored row and its summary decoded (once).
#[derive(Debug, Clone)]
pub struct Finished {
    /// The row as stored (spec, status, kind, reason, t reached, summary).
    pub row: ResultRow,
    /// The summary, decoded: the result record and the final positions.
    pub stored: StoredResult,
}

/// A campaign as its readers see it: its jobs in order, their results decoded once, the
/// labels of this classifier version decoded and ordered by parameters; samples and frames
/// are read on demand ([`CampaignView::samples`], `Store::frames`).
#[derive(Debug, Clone)]
pub struct CampaignView {
    /// The campaign's name (none: every campaign of the store, a view of labels alone).
    pub name: Option<String>,
    /// Its file and text as submitted (none for a name the store does not know).
    pub campaign: Option<StoredCampaign>,
    /// Its jobs in campaign order.
    pub jobs: Vec<JobBrief>,
    results: BTreeMap<i64, Finished>,
    labels: Vec<Labelled>,
    by_job: BTreeMap<i64, usize>,
}

/// The labels of this classifier version of a campaign (or, with `None`, of the whole
/// store), read a page of [`LABEL_PAGE`] jobs at a time in job order and decoded as they
/// come (`Store::labels_after`): a reader that folds the pages holds one page, however many
/// labels there are; one that keeps them ([`CampaignView::load_labels`]) never holds the
/// rows as read and the labels decoded all together (10^5 labels read at once: 458 MB for
/// `settle table`).
pub struct LabelPages<'a> {
    store: &'a Store,
    campaign: Option<i64>,
    after: i64,
    done: bool,
}

/// Jobs whose labels are read in one page.
pub const LABEL_PAGE: usize = 5000;

impl<'a> LabelPages<'a> {
    /// The pages of a campaign's labels (none for a name the store does not know), or of
    /// every label of the store.
    pub async fn open(store: &'a Store, campaign: Option<&str>) -> Result<LabelPages<'a>, StudyError> {
        let (campaign, done) = match campaign {
            Some(name) => match store.campaign_record(name).await? {
                Some(c) => (Some(c.id), false),
                None => (None, true),
            },
            None => (None, false),
        };
        Ok(LabelPages { store, campaign, after: i64::MIN, done })
    }

    /// The next page, in job order; `None` after the last.
    pub async fn next(&mut self) -> Result<Option<Vec<Labelled>>, StudyError> {
        if self.done {
            return Ok(None);
        }
        let version = CLASSIFIER_VERSION as i64;
        let rows = self.store.labels_after((self.campaign, version), self.after, LABEL_PAGE as i64).await?;
        self.done = rows.len() < LABEL_PAGE;
        let Some(last) = rows.last() else { return Ok(None) };
        self.after = last.job;
        Ok(Some(rows.into_iter().map(Labelled::decode).collect::<Result<Vec<_>, _>>()?))
    }
}

async fn labels_in_pages(store: &Store, campaign: Option<&str>) -> Result<Vec<Labelled>, StudyError> {
    let mut pages = LabelPages::open(store, campaign).await?;
    let mut out = Vec::new();
    while let Some(page) = pages.next().await? {
        out.extend(page);
    }
    crate::labels::sort_by_params(&mut out);
    Ok(out)
}

impl CampaignView {
    /// Reads the campaign: jobs, results and labels, one read of each.
    pub async fn load(store: &Store, campaign: &str) -> Result<CampaignView, StudyError> {
        let jobs = store.campaign_jobs(campaign).await?;
        let stored = store.campaign(campaign).await?;
        let mut results = BTreeMap::new();
        for row in store.results(Some(campaign), None).await? {
            let decoded = StoredResult::from_json(&row.result.summary, row.job)?;
            results.insert(row.job, Finished { row, stored: decoded });
        }
        let labels = labels_in_pages(store, Some(campaign)).await?;
        let mut view = CampaignView {
            name: Some(campaign.to_string()),
            campaign: stored,
            jobs,
            results,
            labels,
            by_job: BTreeMap::new(),
        };
        view.index();
        Ok(view)
    }

    /// Reads the campaign's jobs and labels, not its results (read one at a time with
    /// [`CampaignView::result_of`]): for readers of a large campaign that need few results
    /// (the report's sections), so that memory does not grow with every job's summary.
    pub async fn load_lean(store: &Store, campaign: &str) -> Result<CampaignView, StudyError> {
        let labels = labels_in_pages(store, Some(campaign)).await?;
        let mut view = CampaignView {
            name: Some(campaign.to_string()),
            campaign: store.campaign(campaign).await?,
            jobs: store.campaign_jobs(campaign).await?,
            results: BTreeMap::new(),
            labels,
            by_job: BTreeMap::new(),
        };
        view.index();
        Ok(view)
    }

    /// A view of a campaign's name and file alone, with no jobs, results or labels: for a
    /// reader that streams them from the store a page at a time (the paged report's
    /// sections read each job's own).
    pub fn shell(campaign: &str, stored: Option<StoredCampaign>) -> CampaignView {
        CampaignView {
            name: Some(campaign.to_string()),
            campaign: stored,
            jobs: Vec::new(),
            results: BTreeMap::new(),
            labels: Vec::new(),
            by_job: BTreeMap::new(),
        }
    }

    /// A job's result: the one the view holds, or else read from the store and decoded.
    pub async fn result_of(&self, store: &Store, job: i64) -> Result<Option<Finished>, StudyError> {
        if let Some(f) = self.results.get(&job) {
            return Ok(Some(f.clone()));
        }
        let Some(row) = store.result_row(job).await? else { return Ok(None) };
        let stored = StoredResult::from_json(&row.result.summary, row.job)?;
        Ok(Some(Finished { row, stored }))
    }

    /// The labels of a campaign (or, with `None`, of the whole store) alone: no jobs and no
    /// results, for the tables and figures that need nothing else.
    pub async fn load_labels(store: &Store, campaign: Option<&str>) -> Result<CampaignView, StudyError> {
        let labels = labels_in_pages(store, campaign).await?;
        let mut view = CampaignView {
            name: campaign.map(str::to_string),
            campaign: None,
            jobs: Vec::new(),
            results: BTreeMap::new(),
            labels,
            by_job: BTreeMap::new(),
        };
        view.index();
        Ok(view)
    }

    fn index(&mut self) {
        self.by_job = self.labels.iter().enumerate().map(|(i, l)| (l.job, i)).collect();
    }

    /// Labels every finished job that has no label of this classifier version, from the
    /// results already read and each job's samples, stores the labels and adds them to
    /// the view; returns how many.
    pub async fn label_missing(&mut self, store: &Store, now: f64) -> Result<usize, StudyError> {
        let mut new = Vec::new();
        let mut decoded = Vec::new();
        for f in self.results.values().filter(|f| !self.by_job.contains_key(&f.row.job)) {
            let samples = runner::label::samples_of(store, f.row.job).await?;
            let row =
                runner::label::new_label(f.row.job, &runner::label::label_of(&f.row, &f.stored, &samples)?);
            decoded.push(Labelled::decode(queue::LabelRow {
                job: row.job,
                params: f.row.params.clone(),
                label: row.label.clone(),
                metrics: row.metrics.clone(),
            })?);
            new.push(row);
        }
        if new.is_empty() {
            return Ok(0);
        }
        store.put_labels(&new, now).await?;
        self.labels.extend(decoded);
        crate::labels::sort_by_params(&mut self.labels);
        self.index();
        Ok(new.len())
    }

    /// The labels, ordered by their swept parameters (E_G, alpha, d0, phi), then job.
    pub fn labels(&self) -> &[Labelled] {
        &self.labels
    }

    /// A job's label.
    pub fn label(&self, job: i64) -> Option<&Labelled> {
        self.by_job.get(&job).map(|&i| &self.labels[i])
    }

    /// The wall runs' labels (in order).
    pub fn wall(&self) -> impl Iterator<Item = &Labelled> {
        self.labels.iter().filter(|l| l.is_wall())
    }

    /// The free-space runs' labels (in order).
    pub fn free(&self) -> impl Iterator<Item = &Labelled> {
        self.labels.iter().filter(|l| !l.is_wall())
    }

    /// The finished jobs' results, in job order.
    pub fn results(&self) -> impl Iterator<Item = &Finished> {
        self.results.values()
    }

    /// A job's result.
    pub fn result(&self, job: i64) -> Option<&Finished> {
        self.results.get(&job)
    }

    /// A job's samples, decoded (read from the store now: a view does not keep series).
    pub async fn samples(&self, store: &Store, job: i64) -> Result<Vec<SampleRecord>, StudyError> {
        Ok(runner::label::samples_of(store, job).await?)
    }
}
