//! Writing an edit back into the pipeline file with `toml_edit`, which keeps the file's comments,
//! key order and layout: only the values that changed are replaced. A value the stage sweeps is
//! replaced within its sweep (this variant's element), so the other variants stay as they were.

use serde_json::{Map, Value};
use toml_edit::{DocumentMut, Item, TableLike};

use crate::pipeline::{Axis, PathSeg};

/// True when two parameter values are the same: numbers compare by value (`1` and `1.0` are
/// one α), arrays and tables element by element.
pub fn same_value(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => x.as_f64() == y.as_f64(),
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(a, b)| same_value(a, b))
        }
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len()
                && x.iter()
                    .all(|(k, a)| y.get(k).is_some_and(|b| same_value(a, b)))
        }
        _ => a == b,
    }
}

/// True when every key has the same value in both (see [`same_value`]).
pub fn same_params(a: &Map<String, Value>, b: &Map<String, Value>) -> bool {
    same_value(&Value::Object(a.clone()), &Value::Object(b.clone()))
}

fn at<'v>(v: &'v Value, path: &[PathSeg]) -> Option<&'v Value> {
    path.iter().try_fold(v, |v, s| match s {
        PathSeg::Key(k) => v.get(k),
        PathSeg::Index(i) => v.get(i),
    })
}

fn toml_json(v: &toml::Value) -> Value {
    serde_json::to_value(v).unwrap_or(Value::Null)
}

/// A TOML value as `toml_edit` holds it, from its text.
fn edit_value(text: &str) -> Result<toml_edit::Value, String> {
    let doc: DocumentMut = format!("v = {text}")
        .parse()
        .map_err(|e| format!("internal: `{text}` is not a TOML value: {e}"))?;
    doc.get("v")
        .and_then(Item::as_value)
        .cloned()
        .ok_or_else(|| format!("internal: `{text}` is not a TOML value"))
}

fn json_text(v: &Value) -> Result<String, String> {
    super::toml_text(v).ok_or_else(|| format!("{v} cannot be written as TOML"))
}

/// `source` with the `stage` table's parameters changed from `old` (what `source` gives the
/// edited node) to `new`. `axes` are the stage's sweeps in `source`.
pub fn edited_text(
    source: &str,
    stage: &str,
    axes: &[Axis],
    old: &Map<String, Value>,
    new: &Map<String, Value>,
) -> Result<String, String> {
    let mut doc: DocumentMut = source
        .parse()
        .map_err(|e| format!("the pipeline file is not valid TOML any more: {e}"))?;
    let table = doc
        .get_mut("stages")
        .and_then(|s| s.get_mut(stage))
        .and_then(Item::as_table_like_mut)
        .ok_or_else(|| format!("the pipeline has no [stages.{stage}] table"))?;
    let old_all = Value::Object(old.clone());
    for (k, v) in new {
        if old.get(k).is_some_and(|o| same_value(o, v)) {
            continue;
        }
        let key_path = [PathSeg::Key(k.clone())];
        let value = edit_value(&json_text(v)?)?;
        if let Some((axis, j)) = axes
            .iter()
            .find_map(|a| a.paths.iter().position(|p| p == &key_path).map(|j| (a, j)))
        {
            // This variant's position in the sweep: where every zipped key has its value.
            // (`values` holds one row per variant, one value per path.)
            let n = axis
                .values
                .iter()
                .position(|row| {
                    axis.paths.iter().zip(row).all(|(p, x)| {
                        at(&old_all, p).is_some_and(|sv| same_value(&toml_json(x), sv))
                    })
                })
                .ok_or_else(|| {
                    format!("internal: the edited variant is not on the sweep of `{k}`")
                })?;
            let column: Vec<toml::Value> = axis.values.iter().map(|row| row[j].clone()).collect();
            replace_in_sweep(table, k, &column, n, value)?;
        } else if let Some(a) = axes
            .iter()
            .find(|a| a.paths.iter().any(|p| p.len() > 1 && p[0] == key_path[0]))
        {
            return Err(format!(
                "stages.{stage}.{k} holds a sweep inside it (`{}`), which a new value of `{k}` would drop: save to a copy with --save-to, or edit that sweep in the file",
                a.label
            ));
        } else {
            match table.get_mut(k) {
                Some(Item::Value(old)) => {
                    let decor = old.decor().clone();
                    let mut value = value;
                    *value.decor_mut() = decor;
                    *old = value;
                }
                Some(item) => *item = Item::Value(value),
                None => {
                    table.insert(k, Item::Value(value));
                }
            }
        }
    }
    Ok(doc.to_string())
}

/// Replaces element `n` of the sweep at `table[k]` (`{ sweep = [...] }`, or a `from`/`to`/
/// `count` range, which becomes the list of its values) by `value`.
fn replace_in_sweep(
    table: &mut dyn TableLike,
    k: &str,
    values: &[toml::Value],
    n: usize,
    value: toml_edit::Value,
) -> Result<(), String> {
    let sweep = table
        .get_mut(k)
        .and_then(Item::as_table_like_mut)
        .ok_or_else(|| format!("internal: `{k}` is swept but not a table"))?;
    if let Some(arr) = sweep.get_mut("sweep").and_then(Item::as_array_mut) {
        let decor = arr
            .get(n)
            .map(|v| v.decor().clone())
            .ok_or_else(|| format!("internal: the sweep of `{k}` has no element {n}"))?;
        let mut value = value;
        *value.decor_mut() = decor;
        arr.replace_formatted(n, value);
        return Ok(());
    }
    let mut arr = toml_edit::Array::new();
    for (i, v) in values.iter().enumerate() {
        if i == n {
            arr.push_formatted(value.clone());
        } else {
            arr.push_formatted(edit_value(&v.to_string())?);
        }
    }
    for key in ["from", "to", "count"] {
        sweep.remove(key);
    }
    sweep.insert("sweep", Item::Value(toml_edit::Value::Array(arr)));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::Pipeline;
    use serde_json::json;
    use std::path::Path;

    const TEXT: &str = r#"# a comment that stays
[pipeline]
name = "t"
output = "out/t"

[stages.select]
kind = "select"
section = 1.0                 # where the section lies
slices = 8
target = { preset = "bump", base = 0.12, peak = 0.22, center = 0.4, width = 0.8 }
alpha = { sweep = [1.0, 0.7, 0.4] }   # three variants
method = { sweep = ["greedy", "optimal"], zip = "s" }
align = { sweep = ["none", "arrival"], zip = "s" }
"#;

    fn axes(text: &str) -> Vec<Axis> {
        let p = Pipeline::parse(Path::new("t.toml"), text, &[]).unwrap();
        p.stage("select").unwrap().axes.clone()
    }

    fn params(pairs: Value) -> Map<String, Value> {
        pairs.as_object().unwrap().clone()
    }

    #[test]
    fn a_changed_scalar_keeps_its_comment_and_everything_else() {
        let old = params(
            json!({"section": 1.0, "slices": 8, "alpha": 0.7, "method": "greedy", "align": "none"}),
        );
        let mut new = old.clone();
        new.insert("section".into(), json!(0.95));
        new.insert("slices".into(), json!(12));
        let out = edited_text(TEXT, "select", &axes(TEXT), &old, &new).unwrap();
        let expect = TEXT
            .replace("section = 1.0", "section = 0.95")
            .replace("slices = 8", "slices = 12");
        assert_eq!(out, expect);
    }

    #[test]
    fn a_swept_value_is_replaced_within_its_sweep_and_zips_stay_paired() {
        let old = params(json!({"alpha": 0.7, "method": "optimal", "align": "arrival"}));
        let mut new = old.clone();
        new.insert("alpha".into(), json!(0.55));
        new.insert("method".into(), json!("greedy"));
        let out = edited_text(TEXT, "select", &axes(TEXT), &old, &new).unwrap();
        assert!(
            out.contains("alpha = { sweep = [1.0, 0.55, 0.4] }   # three variants"),
            "{out}"
        );
        assert!(
            out.contains(r#"method = { sweep = ["greedy", "greedy"], zip = "s" }"#),
            "{out}"
        );
        assert!(out.starts_with("# a comment that stays\n"));
    }

    #[test]
    fn a_range_sweep_becomes_the_list_of_its_values() {
        let text = TEXT.replace(
            "{ sweep = [1.0, 0.7, 0.4] }",
            "{ from = 0.2, to = 0.6, count = 3 }",
        );
        let old = params(json!({"alpha": 0.6, "method": "greedy", "align": "none"}));
        let mut new = old.clone();
        new.insert("alpha".into(), json!(0.65));
        let out = edited_text(&text, "select", &axes(&text), &old, &new).unwrap();
        let p = Pipeline::parse(Path::new("t.toml"), &out, &[]).unwrap();
        let stage = p.stage("select").unwrap();
        let a = stage.axes.iter().find(|a| a.label == "alpha").unwrap();
        let vals: Vec<f64> = a
            .values
            .iter()
            .map(|row| row[0].as_float().unwrap())
            .collect();
        assert_eq!(vals, vec![0.2, 0.4, 0.65]);
    }

    #[test]
    fn a_drawn_target_replaces_the_preset_and_parses_back_exactly() {
        let old = params(
            json!({"target": {"preset": "bump", "base": 0.12, "peak": 0.22, "center": 0.4, "width": 0.8}}),
        );
        let mut new = old.clone();
        let pts = json!({"points": [[0.0, 0.1], [0.3, 0.123456789012345], [0.8, 1e-7]]});
        new.insert("target".into(), pts.clone());
        let out = edited_text(TEXT, "select", &axes(TEXT), &old, &new).unwrap();
        let t: toml::Table = toml::from_str(&out).unwrap();
        let got = toml_json(&t["stages"]["select"]["target"]);
        assert!(same_value(&got, &pts), "{got}");
    }

    #[test]
    fn a_key_left_at_its_default_is_added() {
        let old = params(json!({"fixed_slice": 1}));
        let new = params(json!({"fixed_slice": 3}));
        let out = edited_text(TEXT, "select", &axes(TEXT), &old, &new).unwrap();
        let t: toml::Table = toml::from_str(&out).unwrap();
        assert_eq!(t["stages"]["select"]["fixed_slice"].as_integer(), Some(3));
    }

    #[test]
    fn numbers_compare_by_value() {
        assert!(same_value(&json!(1), &json!(1.0)));
        assert!(!same_value(&json!(1), &json!(1.5)));
        assert!(same_value(&json!({"a": [1, 2.0]}), &json!({"a": [1.0, 2]})));
        assert!(!same_value(&json!({"a": 1}), &json!({"a": 1, "b": 2})));
    }
}
