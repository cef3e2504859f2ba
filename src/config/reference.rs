//! The configuration reference (`starplate config reference`, `docs/config-reference.md`),
//! generated from the configuration types themselves: their doc comments, types and defaults,
//! through their JSON Schema (schemars). A test compares the committed file with this output,
//! so the reference cannot drift from the code.

use serde_json::Value;

/// The JSON Schema of [`super::Config`], built once.
pub fn schema() -> &'static Value {
    static SCHEMA: std::sync::OnceLock<Value> = std::sync::OnceLock::new();
    SCHEMA.get_or_init(|| {
        serde_json::to_value(schemars::schema_for!(super::Config)).expect("a schema is JSON")
    })
}

/// `p` with a `$ref` resolved against `defs` (its own description and default kept).
pub(super) fn resolve<'a>(p: &'a Value, defs: &'a Value) -> &'a Value {
    p.get("$ref")
        .and_then(Value::as_str)
        .and_then(|r| r.strip_prefix("#/$defs/"))
        .and_then(|name| defs.get(name))
        .unwrap_or(p)
}

fn one_line(s: &str) -> String {
    s.split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .replace('|', "\\|")
}

/// The choices of an enum schema: (value, description).
fn choices(r: &Value) -> Option<Vec<(String, String)>> {
    if let Some(v) = r.get("oneOf").and_then(Value::as_array) {
        let c: Option<Vec<_>> = v
            .iter()
            .map(|x| {
                let value = x
                    .get("const")
                    .or_else(|| x.get("enum").and_then(|e| e.get(0)))?;
                Some((
                    value.as_str()?.to_owned(),
                    x.get("description")
                        .and_then(Value::as_str)
                        .map(one_line)
                        .unwrap_or_default(),
                ))
            })
            .collect();
        return c;
    }
    r.get("enum").and_then(Value::as_array).map(|v| {
        v.iter()
            .filter_map(Value::as_str)
            .map(|s| (s.to_owned(), String::new()))
            .collect()
    })
}

/// A short type name: float, integer, bool, string, [float; 2], list of …, one of ….
fn type_name(p: &Value, defs: &Value) -> String {
    let r = resolve(p, defs);
    if let Some(c) = choices(r) {
        return format!(
            "one of {}",
            c.iter()
                .map(|(v, _)| format!("`{v}`"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let types: Vec<&str> = match r.get("type") {
        Some(Value::String(t)) => vec![t.as_str()],
        Some(Value::Array(v)) => v.iter().filter_map(Value::as_str).collect(),
        _ => Vec::new(),
    };
    let optional = types.contains(&"null");
    let base = types.iter().find(|t| **t != "null").copied().unwrap_or("");
    let name = match base {
        "number" => "float".to_owned(),
        "integer" => "integer".to_owned(),
        "boolean" => "bool".to_owned(),
        "string" => "string".to_owned(),
        "object" => "table".to_owned(),
        "array" => {
            let item = r
                .get("items")
                .map_or_else(|| "value".to_owned(), |i| type_name(i, defs));
            match (r.get("minItems"), r.get("maxItems")) {
                (Some(a), Some(b)) if a == b => format!("[{item}; {a}]"),
                _ => format!("list of {item}"),
            }
        }
        "" if r.get("properties").is_some() => "table".to_owned(),
        "" => "value".to_owned(),
        other => other.to_owned(),
    };
    if optional {
        format!("{name}, optional")
    } else {
        name
    }
}

fn default_text(p: &Value) -> String {
    match p.get("default") {
        None | Some(Value::Null) => "—".to_owned(),
        Some(v) => format!("`{}`", v.to_string().replace('|', "\\|")),
    }
}

/// The rows of the table `r` at `path`, then its sub-tables, into `out`.
fn section(path: &str, header: &str, r: &Value, defs: &Value, out: &mut String) {
    let Some(props) = r.get("properties").and_then(Value::as_object) else {
        return;
    };
    let mut rows = Vec::new();
    let mut subs = Vec::new();
    for (k, p) in props {
        let q = resolve(p, defs);
        let key = if path.is_empty() {
            k.clone()
        } else {
            format!("{path}.{k}")
        };
        let item = q.get("items").map(|i| resolve(i, defs));
        if q.get("properties").is_some() {
            subs.push((key, format!("[{}]", key_path(path, k)), q));
        } else if let Some(i) = item.filter(|i| i.get("properties").is_some()) {
            rows.push(row(k, p, defs, " (a list of tables, below)"));
            subs.push((key.clone(), format!("[[{}]]", key_path(path, k)), i));
        } else {
            rows.push(row(k, p, defs, ""));
        }
    }
    if !rows.is_empty() {
        out.push_str(&format!("\n## `{header}`\n\n"));
        if let Some(d) = r.get("description").and_then(Value::as_str) {
            out.push_str(&format!("{}\n\n", one_line(d)));
        }
        out.push_str("| key | type | default | meaning |\n|---|---|---|---|\n");
        for r in rows {
            out.push_str(&r);
        }
    }
    for (key, h, q) in subs {
        section(&key, &h, q, defs, out);
    }
}

fn key_path(path: &str, k: &str) -> String {
    if path.is_empty() {
        k.to_owned()
    } else {
        format!("{path}.{k}")
    }
}

fn row(k: &str, p: &Value, defs: &Value, note: &str) -> String {
    let r = resolve(p, defs);
    let mut meaning = p
        .get("description")
        .or_else(|| r.get("description"))
        .and_then(Value::as_str)
        .map(one_line)
        .unwrap_or_default();
    if let Some(c) = choices(r) {
        let described: Vec<String> = c
            .iter()
            .filter(|(_, d)| !d.is_empty())
            .map(|(v, d)| format!("`{v}`: {d}"))
            .collect();
        if !described.is_empty() {
            meaning = format!("{meaning} {}", described.join("; "));
        }
    }
    format!(
        "| `{k}` | {} | {} | {}{note} |\n",
        type_name(p, defs),
        default_text(p),
        meaning.trim()
    )
}

/// The reference as Markdown: a table of keys (type, default, meaning) per TOML table.
pub fn markdown() -> String {
    let s = schema();
    let defs = s.get("$defs").unwrap_or(&Value::Null);
    let mut out = String::from(
        "# Configuration reference\n\nGenerated from the code by `starplate config reference` \
         (the configuration types' doc comments, types and defaults); `tests/config.rs` checks \
         that this file matches, so it cannot drift. Every key is optional; units are in the \
         key names (`_mm`, `_um`, `_px`, `_s`, `_c`, `_deg`, `_arcsec`, `_e`, `_adu`, `_nm`) \
         and in the meanings. `starplate config default` prints the same defaults as a \
         commented TOML file.\n",
    );
    section("", "top level (before any table)", s, defs, &mut out);
    out
}
