//! Labels counted by the database: the groups of a campaign's labels by the values of some
//! parameters, each group's size and the sums and counts of some of its typed values, so
//! that a reader of a 10^5-job campaign's table receives a row a group, not a row a job
//! (sqlx hands over about 3 µs a row on this machine's SQLite: 10^5 labels and their 5 x
//! 10^5 parameter rows took 2 s of `settle table`'s 3 s).

use sqlx::any::AnyRow;
use sqlx::AnyConnection;
use sqlx::Row;

use crate::error::QueueError;
use crate::open::Store;
use crate::types::LabelRow;

/// One group of labels of one classifier version ([`Store::label_table`]): the labels
/// whose jobs have these values of the parameters asked for, and this label.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelGroup {
    /// The parameters' values, in the order asked for (None: the jobs lack the parameter).
    pub params: Vec<Option<f64>>,
    /// The label.
    pub label: String,
    /// How many labels the group has.
    pub count: i64,
    /// For each value asked to be summed: its sum over the group's labels that have it
    /// (a number, not null), and how many have it.
    pub sums: Vec<(f64, i64)>,
    /// For each (value, bound) asked: how many of the group's labels have it below the bound.
    pub below: Vec<i64>,
}

/// `$k` placeholders numbered in the order they are asked for.
struct Marks(usize);

impl Marks {
    fn next(&mut self) -> String {
        self.0 += 1;
        format!("${}", self.0)
    }
}

impl Store {
    /// The labels of classifier version `version` (of campaign `campaign`, or of the whole
    /// store) grouped by their jobs' values of the parameters `params` and by label, counted
    /// by the database (for each group its size, the sum and count of each label value named
    /// in `sums`, and how many labels have each value of `below` under its bound; groups in
    /// no particular order), and the labels that say `saying` whole with their jobs'
    /// parameters, in job order (the few a reader needs whole: an undetermined label's
    /// reason). Both read in one snapshot ([`Store::snapshot`]): one state of a store that
    /// may be relabelled meanwhile. Names and bounds are bound, never written into the SQL.
    pub async fn label_table(
        &self,
        (campaign, version): (Option<i64>, i64),
        (params, sums, below): (&[&str], &[&str], &[(&str, f64)]),
        saying: &str,
    ) -> Result<(Vec<LabelGroup>, Vec<LabelRow>), QueueError> {
        let db = self.db();
        let mut tx = self.snapshot().await?;
        let groups = self.groups_on(&mut tx, (campaign, version), Asked { params, sums, below }).await?;
        let rows = saying_on(&mut tx, (campaign, version), saying).await.map_err(&db)?;
        tx.commit().await.map_err(&db)?;
        Ok((groups, self.with_params(rows).await?))
    }

    async fn groups_on(
        &self,
        conn: &mut AnyConnection,
        (campaign, version): (Option<i64>, i64),
        Asked { params, sums, below }: Asked<'_>,
    ) -> Result<Vec<LabelGroup>, QueueError> {
        let db = self.db();
        let mut marks = Marks(0);
        let (member, version_mark) = match campaign {
            Some(_) => {
                let c = marks.next();
                (format!(" JOIN memberships m ON m.job_id = l.job_id AND m.campaign_id = {c}"), marks.next())
            }
            None => (String::new(), marks.next()),
        };
        let mut joins = String::new();
        let mut group = Vec::new();
        for k in 0..params.len() {
            joins.push_str(&format!(
                " LEFT JOIN params p{k} ON p{k}.job_id = l.job_id AND p{k}.name = {}",
                marks.next()
            ));
            group.push(format!("p{k}.value"));
        }
        let value_join = |alias: String, mark: String| {
            format!(
                " LEFT JOIN label_values {alias} ON {alias}.job_id = l.job_id AND {alias}.classifier_version = l.classifier_version AND {alias}.name = {mark}"
            )
        };
        let mut cols = Vec::new();
        for k in 0..sums.len() {
            joins.push_str(&value_join(format!("s{k}"), marks.next()));
            cols.push(format!("SUM(s{k}.value), COUNT(s{k}.value)"));
        }
        for k in 0..below.len() {
            joins.push_str(&value_join(format!("b{k}"), marks.next()));
            cols.push(format!("SUM(CASE WHEN b{k}.value < {} THEN 1 ELSE 0 END)", marks.next()));
        }
        let mut head = group.clone();
        head.push("l.label".into());
        head.push("COUNT(*)".into());
        head.extend(cols);
        group.push("l.label".into());
        let sql = format!(
            "SELECT {} FROM labels l{member}{joins} WHERE l.classifier_version = {version_mark} GROUP BY {}",
            head.join(", "),
            group.join(", ")
        );
        let mut q = sqlx::query(&sql);
        if let Some(c) = campaign {
            q = q.bind(c);
        }
        q = q.bind(version);
        for n in params.iter().chain(sums) {
            q = q.bind(*n);
        }
        for (n, bound) in below {
            q = q.bind(*n).bind(*bound);
        }
        let rows = q.fetch_all(&mut *conn).await.map_err(&db)?;
        let np = params.len();
        rows.iter()
            .map(|r| {
                Ok(LabelGroup {
                    params: (0..np).map(|k| r.try_get::<Option<f64>, _>(k)).collect::<Result<_, _>>()?,
                    label: r.try_get(np)?,
                    count: r.try_get(np + 1)?,
                    sums: (0..sums.len())
                        .map(|k| {
                            let sum: Option<f64> = r.try_get(np + 2 + 2 * k)?;
                            Ok((sum.unwrap_or(0.0), r.try_get::<i64, _>(np + 3 + 2 * k)?))
                        })
                        .collect::<Result<_, sqlx::Error>>()?,
                    below: (0..below.len())
                        .map(|k| {
                            r.try_get::<Option<i64>, _>(np + 2 + 2 * sums.len() + k).map(|v| v.unwrap_or(0))
                        })
                        .collect::<Result<_, _>>()?,
                })
            })
            .collect::<Result<Vec<_>, sqlx::Error>>()
            .map_err(db)
    }

    /// Label rows of `SELECT l.job_id, l.label, l.metrics` with their jobs' parameters.
    async fn with_params(&self, rows: Vec<AnyRow>) -> Result<Vec<LabelRow>, QueueError> {
        let ids: Vec<i64> = rows.iter().map(|r| r.get(0)).collect();
        let mut params = self.params_of(&ids).await?;
        self.count_reads(&self.reads.labels, &self.reads.label_rows, rows.len());
        Ok(rows
            .iter()
            .map(|r| {
                let job: i64 = r.get(0);
                crate::read::label_row(r, params.remove(&job).unwrap_or_default())
            })
            .collect())
    }
}

/// What [`Store::label_table`] is asked to group by, sum and count below a bound.
struct Asked<'a> {
    params: &'a [&'a str],
    sums: &'a [&'a str],
    below: &'a [(&'a str, f64)],
}

/// The labels of a version that say `label`, in job order, on a connection.
async fn saying_on(
    conn: &mut AnyConnection,
    (campaign, version): (Option<i64>, i64),
    label: &str,
) -> Result<Vec<AnyRow>, sqlx::Error> {
    let sql = "SELECT l.job_id, l.label, l.metrics FROM labels l
               WHERE ($1 IS NULL OR EXISTS (SELECT 1 FROM memberships m WHERE m.job_id = l.job_id AND m.campaign_id = $1))
                 AND l.classifier_version = $2 AND l.label = $3 ORDER BY l.job_id";
    sqlx::query(sql).bind(campaign).bind(version).bind(label).fetch_all(&mut *conn).await
}
