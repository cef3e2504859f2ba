//! `starplate validate FILE`: every error of a configuration at once, each with its
//! file:line:column. Unknown keys are found by walking the file against the configuration's
//! JSON Schema ([`super::reference::schema`]), with a did-you-mean among the keys allowed
//! there; they are then left out and the rest is parsed and validated part by part
//! ([`super::Config::validation_errors`]), each error placed at its key in the file. A type
//! error (a string where a number belongs) still stops the parse at the first one.

use std::path::Path;

use super::reference::resolve;
use serde_json::Value;
use toml_edit::{ImDocument, Item, Table};

use crate::error::Error;
use crate::text;

/// The object schema of `p` ($ref and Option's anyOf resolved), if it is one.
fn object<'a>(p: &'a Value, defs: &'a Value) -> Option<&'a Value> {
    let r = resolve(p, defs);
    if r.get("properties").is_some() {
        return Some(r);
    }
    r.get("anyOf")
        .and_then(Value::as_array)?
        .iter()
        .find_map(|a| object(a, defs))
}

/// The schema of the elements of an array property `p`.
fn items<'a>(p: &'a Value, defs: &'a Value) -> Option<&'a Value> {
    resolve(p, defs).get("items").and_then(|i| object(i, defs))
}

struct Walk<'a> {
    text: &'a str,
    path: &'a Path,
    defs: &'a Value,
    errors: Vec<Error>,
    unknown: Vec<Vec<String>>,
}

impl Walk<'_> {
    fn unknown_key(
        &mut self,
        at: &[String],
        key: &str,
        span: Option<std::ops::Range<usize>>,
        allowed: &[&str],
    ) {
        let (line, column) = span.map_or((1, 1), |s| super::line_column(self.text, s.start));
        let best = allowed
            .iter()
            .map(|c| (text::edit_distance(key, c), *c))
            .min();
        let hint = match best {
            Some((d, c)) if d <= (c.len() / 3).max(1) => format!(" (did you mean `{c}`?)"),
            _ => String::new(),
        };
        let table = if at.is_empty() {
            "the top level".to_owned()
        } else {
            format!("`[{}]`", at.join("."))
        };
        self.errors.push(Error::Config {
            path: self.path.to_owned(),
            line,
            column,
            key: None,
            message: format!("unknown key `{key}` in {table}{hint}"),
        });
        let mut full = at.to_vec();
        full.push(key.to_owned());
        self.unknown.push(full);
    }

    fn table<'t>(
        &mut self,
        at: &[String],
        entries: impl Iterator<Item = (&'t str, &'t Item, Option<std::ops::Range<usize>>)>,
        schema: &Value,
    ) {
        let props = schema.get("properties").and_then(Value::as_object);
        let allowed: Vec<&str> = props
            .map(|p| p.keys().map(String::as_str).collect())
            .unwrap_or_default();
        for (k, item, span) in entries {
            let Some(p) = props.and_then(|p| p.get(k)) else {
                self.unknown_key(at, k, span, &allowed);
                continue;
            };
            let mut here = at.to_vec();
            here.push(k.to_owned());
            self.item(&here, item, p);
        }
    }

    fn item(&mut self, at: &[String], item: &Item, p: &Value) {
        let defs = self.defs;
        match item {
            Item::Table(t) => {
                if let Some(s) = object(p, defs) {
                    self.table(at, entries(t), s);
                }
            }
            Item::ArrayOfTables(a) => {
                if let Some(s) = items(p, defs) {
                    for (i, t) in a.iter().enumerate() {
                        let mut here = at.to_vec();
                        if let Some(last) = here.last_mut() {
                            last.push_str(&format!("[{i}]"));
                        }
                        self.table(&here, entries(t), s);
                    }
                }
            }
            Item::Value(v) => self.value(at, v, p),
            Item::None => {}
        }
    }

    fn value(&mut self, at: &[String], v: &toml_edit::Value, p: &Value) {
        let defs = self.defs;
        match v {
            toml_edit::Value::InlineTable(t) => {
                if let Some(s) = object(p, defs) {
                    let e = t.iter().map(|(k, v)| {
                        let span = t.key(k).and_then(toml_edit::Key::span);
                        (k, v, span)
                    });
                    let list: Vec<(&str, &toml_edit::Value, Option<std::ops::Range<usize>>)> =
                        e.collect();
                    let props = s.get("properties").and_then(Value::as_object);
                    let allowed: Vec<&str> = props
                        .map(|p| p.keys().map(String::as_str).collect())
                        .unwrap_or_default();
                    for (k, v, span) in list {
                        match props.and_then(|p| p.get(k)) {
                            None => self.unknown_key(at, k, span, &allowed),
                            Some(q) => {
                                let mut here = at.to_vec();
                                here.push(k.to_owned());
                                self.value(&here, v, q);
                            }
                        }
                    }
                }
            }
            toml_edit::Value::Array(a) => {
                if let Some(s) = items(p, defs) {
                    for (i, e) in a.iter().enumerate() {
                        let mut here = at.to_vec();
                        if let Some(last) = here.last_mut() {
                            last.push_str(&format!("[{i}]"));
                        }
                        self.value(&here, e, s);
                    }
                }
            }
            _ => {}
        }
    }
}

fn entries(t: &Table) -> impl Iterator<Item = (&str, &Item, Option<std::ops::Range<usize>>)> {
    t.iter()
        .map(move |(k, v)| (k, v, t.key(k).and_then(toml_edit::Key::span)))
}

/// The span of the value at the dotted `key` (`a.b[2].c`) in `doc`, if the file gives it.
fn span_of(doc: &ImDocument<String>, key: &str) -> Option<std::ops::Range<usize>> {
    let mut item: &Item = doc.as_item();
    for seg in key.split('.') {
        let (name, index) = match seg.split_once('[') {
            Some((n, rest)) => (n, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (seg, None),
        };
        item = item.get(name)?;
        if let Some(i) = index {
            item = item.get(i)?;
        }
    }
    item.span()
        .or_else(|| item.as_value().and_then(toml_edit::Value::span))
}

/// Every error of the configuration `text` (from `path`), each placed in the file where it can
/// be; empty when it is valid. A batch job's frames are checked too.
pub fn check(text: &str, path: &Path) -> Vec<Error> {
    let doc = match ImDocument::parse(text.to_owned()) {
        Ok(d) => d,
        Err(e) => {
            let (line, column) = e
                .span()
                .map_or((1, 1), |s| super::line_column(text, s.start));
            return vec![Error::Config {
                path: path.to_owned(),
                line,
                column,
                key: None,
                message: e.message().to_owned(),
            }];
        }
    };
    let schema = super::reference::schema();
    let defs = schema.get("$defs").unwrap_or(&Value::Null);
    let mut walk = Walk {
        text,
        path,
        defs,
        errors: Vec::new(),
        unknown: Vec::new(),
    };
    walk.table(&[], entries(doc.as_table()), schema);
    let mut errors = walk.errors;
    // The rest without the unknown keys: parsed, then validated part by part.
    let mut clean = match toml::from_str::<toml::Table>(text) {
        Ok(t) => toml::Value::Table(t),
        Err(_) => return errors,
    };
    for k in &walk.unknown {
        remove(&mut clean, k);
    }
    let clean_text = toml::to_string(&clean).unwrap_or_default();
    let parsed = if walk.unknown.is_empty() {
        super::Config::parse_with_preset(text, path)
    } else {
        super::Config::parse_with_preset(&clean_text, path)
    };
    let cfg = match parsed {
        Ok(c) => c,
        Err(e) => {
            // A type error: at its place in the original file when it can be found.
            errors.push(match e {
                Error::Config {
                    key: Some(k),
                    message,
                    ..
                } if walk.unknown.is_empty() || span_of(&doc, &k).is_some() => {
                    let (line, column) =
                        span_of(&doc, &k).map_or((1, 1), |s| super::line_column(text, s.start));
                    Error::Config {
                        path: path.to_owned(),
                        line,
                        column,
                        key: Some(k),
                        message,
                    }
                }
                other => other,
            });
            return errors;
        }
    };
    let place = |key: String, message: String| match span_of(&doc, &key) {
        Some(s) => {
            let (line, column) = super::line_column(text, s.start);
            Error::Config {
                path: path.to_owned(),
                line,
                column,
                key: Some(key),
                message,
            }
        }
        None => Error::Invalid {
            key,
            message: format!("{message} (in {})", path.display()),
        },
    };
    for e in cfg.validation_errors() {
        errors.push(match e {
            // The key leads the placed error already.
            Error::OutOfRange { key, value, range } => place(
                key,
                format!("= {value} is out of range: valid values are {range}"),
            ),
            Error::Invalid { key, message } => place(key, message),
            other => other,
        });
    }
    // In file order; errors without a place last.
    errors.sort_by_key(|e| match e {
        Error::Config { line, column, .. } => (*line, *column),
        _ => (usize::MAX, 0),
    });
    if errors.is_empty() {
        if let Err(e) = super::batch_plan::plan(&cfg) {
            errors.push(e);
        }
    }
    errors
}

/// Removes the dotted `key` (segments, `name[i]` for list elements) from `v`.
fn remove(v: &mut toml::Value, key: &[String]) {
    let Some((first, rest)) = key.split_first() else {
        return;
    };
    let (name, index) = match first.split_once('[') {
        Some((n, r)) => (n, r.trim_end_matches(']').parse::<usize>().ok()),
        None => (first.as_str(), None),
    };
    if rest.is_empty() && index.is_none() {
        if let Some(t) = v.as_table_mut() {
            t.remove(name);
        }
        return;
    }
    let Some(next) = v.get_mut(name) else {
        return;
    };
    let next = match index {
        Some(i) => match next.get_mut(i) {
            Some(n) => n,
            None => return,
        },
        None => next,
    };
    remove(next, rest);
}
