//! Editing a campaign file's text: the variants and refinements that studies derive from
//! a campaign, as new campaign texts (parsed and checked by `Campaign::parse` like any).

use crate::{resolve, CampaignError};

fn doc(path: &str, text: &str) -> Result<toml::Table, CampaignError> {
    toml::from_str(text).map_err(|e| CampaignError { file: path.to_string(), message: e.to_string() })
}

fn out(path: &str, doc: &toml::Table) -> Result<String, CampaignError> {
    toml::to_string(doc).map_err(|e| CampaignError { file: path.to_string(), message: e.to_string() })
}

/// The campaign text `text` (of the file `path`) renamed `name`, with `points` appended to
/// its `[[points]]`.
pub fn with_points(
    path: &str,
    text: &str,
    name: &str,
    points: &[toml::Table],
) -> Result<String, CampaignError> {
    let mut doc = doc(path, text)?;
    doc.insert("name".into(), toml::Value::String(name.into()));
    let mut all: Vec<toml::Value> = match doc.remove("points") {
        Some(toml::Value::Array(a)) => a,
        _ => Vec::new(),
    };
    all.extend(points.iter().cloned().map(toml::Value::Table));
    if !all.is_empty() {
        doc.insert("points".into(), toml::Value::Array(all));
    }
    out(path, &doc)
}

/// The campaign text `text` (of the file `path`) renamed `name`, with the axis
/// `[axes] key = [value]`: one choice the campaign holds fixed set to `value`. A key the
/// campaign already sweeps (under any spelling of its path) is refused.
pub fn with_axis(
    path: &str,
    text: &str,
    name: &str,
    key: &str,
    value: &toml::Value,
) -> Result<String, CampaignError> {
    let err = |message: String| CampaignError { file: path.to_string(), message };
    let mut doc = doc(path, text)?;
    doc.insert("name".into(), toml::Value::String(name.into()));
    let axes = doc.entry("axes").or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let axes = axes.as_table_mut().ok_or_else(|| err("`axes` is not a table".into()))?;
    let target = resolve(key).map_err(err)?;
    if axes.keys().any(|k| resolve(k).ok() == Some(target)) {
        return Err(err(format!(
            "{key}: the campaign already sweeps `{target}`; vary a choice it holds fixed"
        )));
    }
    axes.insert(key.to_string(), toml::Value::Array(vec![value.clone()]));
    if target == "wall.blakelet" && value.as_str() == Some("printed") {
        // varied on purpose, for the comparison: the variant says so
        doc.insert("allow_printed_blakelet".into(), toml::Value::Boolean(true));
    }
    out(path, &doc)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "name = \"c\"\n[base.sheet]\nn = 5\n[base.wall]\nd0 = 1.5\n[axes]\ne_g = [1.0, 8.0]\n[run]\nt_end = 2.0\nsample_dt = 1.0\n";

    #[test]
    fn points_and_axes_give_campaigns_that_parse() {
        let mut p = toml::Table::new();
        p.insert("e_g".into(), toml::Value::Float(3.0));
        let t = with_points("c.toml", TEXT, "c.refine", &[p]).unwrap();
        let c = crate::Campaign::parse("c.refine.toml", &t).unwrap();
        assert_eq!(c.file.name, "c.refine");
        assert_eq!(c.jobs.len(), 3);
        let t = with_axis("c.toml", TEXT, "c.d_lim", "d_lim", &toml::Value::Float(0.3)).unwrap();
        let c = crate::Campaign::parse("v.toml", &t).unwrap();
        assert_eq!(c.jobs.len(), 2);
        let e = with_axis("c.toml", TEXT, "x", "sheet.e_g", &toml::Value::Float(2.0)).unwrap_err();
        assert!(e.to_string().starts_with("c.toml: sheet.e_g: the campaign already sweeps"), "{e}");
    }
}
