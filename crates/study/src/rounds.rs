//! The loop the adaptive studies share (`settle refine`, `settle map`): each round's
//! campaign is the base with the points found so far as `[[points]]`; the binary works it
//! (submits it, runs its jobs through the store); the labels of that round's jobs decide
//! the next round's points. A campaign of the same name stored by an earlier call is
//! replayed: its rounds are found in the store (labels are deterministic, so the same
//! points come out) and it is worked once, as stored, so an interrupted call goes on and a
//! finished one computes nothing.

use std::collections::BTreeSet;

use queue::Store;
use sweep::Campaign;

use crate::error::StudyError;
use crate::grid::GridKey;
use crate::labels::Labelled;

/// One round's campaign, for the binary to work.
#[derive(Debug, Clone, Copy)]
pub struct Round<'a> {
    /// The campaign file it is stored under.
    pub file: &'a str,
    /// Its text.
    pub text: &'a str,
    /// Parsed.
    pub campaign: &'a Campaign,
    /// Whether the text is new (to be written to `file` before it is worked) rather than
    /// the definition an earlier call stored.
    pub new: bool,
}

/// Where the rounds ended.
#[derive(Debug, Clone)]
pub struct Rounds {
    /// The last round's campaign text.
    pub text: String,
    /// The last round's campaign.
    pub campaign: Campaign,
    /// The last round's labels (of its jobs only).
    pub labels: Vec<Labelled>,
    /// Rounds that added points.
    pub rounds: usize,
    /// Points added beyond the grid.
    pub points: usize,
}

/// The labels of `c`'s jobs only (the store's campaign may hold later rounds' points).
pub fn of_round(c: &Campaign, labels: Vec<Labelled>) -> Vec<Labelled> {
    let key = |p: &mut dyn Iterator<Item = (&str, f64)>| {
        let mut k: Vec<(String, GridKey)> = p.map(|(n, v)| (n.to_string(), GridKey::of(v))).collect();
        k.sort();
        k
    };
    let mine: BTreeSet<Vec<(String, GridKey)>> =
        c.jobs.iter().map(|j| key(&mut j.params.iter().map(|(k, v)| (k.as_str(), *v)))).collect();
    labels
        .into_iter()
        .filter(|l| mine.contains(&key(&mut l.params.iter().map(|(k, v)| (k.as_str(), *v)))))
        .collect()
}

/// How a call goes on from a campaign of the same name that an earlier call stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resume {
    /// Replay its rounds: each round's points are recomputed from the labels and found in
    /// the store (refine: its depth counts the rounds).
    Rounds,
    /// Start from all its points (map: a call with other options, such as a smaller width
    /// or a larger budget, goes on from every point already run).
    Points,
}

/// Runs the rounds of the campaign `name` derived from `base_text` (stored as `file`):
/// `next` is given each round's number (0 for the grid), campaign and labels and returns
/// the points to add (none ends the loop); `work` works a round's campaign (and may stop
/// the loop with an error); `say` is told the number and new points of each round that is
/// worked as new (not of the rounds replayed from the store).
#[allow(clippy::too_many_arguments)]
pub async fn run<E: From<StudyError>>(
    store: &Store,
    name: &str,
    base_text: &str,
    file: &str,
    resume: Resume,
    mut next: impl FnMut(usize, &Campaign, &[Labelled]) -> Result<Vec<toml::Table>, StudyError>,
    mut work: impl AsyncFnMut(Round<'_>) -> Result<(), E>,
    mut say: impl FnMut(usize, usize),
) -> Result<Rounds, E> {
    let earlier = match store.campaign(name).await.map_err(StudyError::from)? {
        Some(s) => Campaign::parse(&s.file, &s.definition).ok().map(|c| (s, c)),
        None => None,
    };
    let mut worked_earlier = false;
    let mut points: Vec<toml::Table> = match (&earlier, resume) {
        (Some((s, _)), Resume::Points) => stored_points(s, name)?,
        _ => Vec::new(),
    };
    if !points.is_empty() {
        // the stored points must fit this call's base (a seed axis added or dropped by
        // other options makes them refuse): say so rather than the parser's words alone
        let text = sweep::edit::with_points(file, base_text, name, &points)
            .map_err(|e| StudyError::Study(e.to_string()))?;
        if let Err(e) = Campaign::parse(file, &text) {
            return Err(StudyError::Study(format!(
                "the store's campaign `{name}` was made with options that do not fit this call's (such as another --replicates): its points do not parse here ({e}); rerun with the options it was made with"
            ))
            .into());
        }
    }
    let mut rounds = 0;
    let mut added = 0;
    loop {
        let text = sweep::edit::with_points(file, base_text, name, &points)
            .map_err(|e| StudyError::Study(e.to_string()))?;
        let c = Campaign::parse(file, &text).map_err(|e| StudyError::Study(e.to_string()))?;
        let known =
            earlier.as_ref().filter(|(_, e)| c.jobs.iter().all(|j| e.jobs.iter().any(|k| k.hash == j.hash)));
        match known {
            Some((s, e)) if !worked_earlier => {
                worked_earlier = true;
                work(Round { file: &s.file, text: &s.definition, campaign: e, new: false }).await?;
            }
            Some(_) => {}
            None => {
                if rounds > 0 {
                    say(rounds, added);
                }
                work(Round { file, text: &text, campaign: &c, new: true }).await?
            }
        }
        let all = crate::labels::decode_all(
            store.labels(Some(name), classify::CLASSIFIER_VERSION as i64).await.map_err(StudyError::from)?,
        )?;
        let labels = of_round(&c, all);
        let new = next(rounds, &c, &labels)?;
        if new.is_empty() {
            return Ok(Rounds { text, campaign: c, labels, rounds, points: points.len() });
        }
        rounds += 1;
        added = new.len();
        points.extend(new);
    }
}

/// The `[[points]]` of a stored campaign's definition.
fn stored_points(s: &queue::StoredCampaign, name: &str) -> Result<Vec<toml::Table>, StudyError> {
    let doc: toml::Table = toml::from_str(&s.definition).map_err(|e| {
        StudyError::Study(format!("the stored campaign {name} ({}) does not parse: {e}", s.file))
    })?;
    Ok(match doc.get("points") {
        Some(toml::Value::Array(a)) => a.iter().filter_map(|v| v.as_table().cloned()).collect(),
        _ => Vec::new(),
    })
}
