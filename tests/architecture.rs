//! The library's layering, read from `src/` (STYLE.md, principle 6):
//!
//! ```text
//! applications   batch  budget  campaign  benchmark (and the binary: main.rs, cli/)
//!      ↓
//! config         parses and validates a run; builds the domain's values (config::build)
//!      ↓
//! domain         scene sky optics model gpu render views rig inject truth frame centroid
//!                attitude decouple io tiling types error text
//! ```
//!
//! Arrows point from the importer to what it imports. The test fails when a domain module
//! imports `config` or an application module, when `config` imports an application module,
//! or when the imports between the library's files form any cycle (a file's own submodules
//! included). An import is every `crate::…`, `super::…` and `self::…` path of a file, in a
//! `use` tree or inline, outside comments, strings and `#[cfg(test)]` items (unit tests may
//! build their inputs from a configuration; they are not part of the library's graph). Each
//! path counts as an import of the longest module it names.
//!
//! The comparator's self-test: a small synthetic tree with a cycle and a domain → config import
//! must be reported as both.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Modules above the configuration.
const APPLICATIONS: &[&str] = &["batch", "budget", "campaign", "benchmark"];

/// Every library source file (not the binary's `main.rs` and `cli/`), by module path.
fn modules(src: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let rel = p.strip_prefix(src).unwrap().to_string_lossy().into_owned();
            if rel == "main.rs" || rel == "cli" || rel.starts_with("bin") {
                continue;
            }
            if p.is_dir() {
                stack.push(p);
            } else if rel.ends_with(".rs") {
                out.insert(module_of(&rel), std::fs::read_to_string(&p).unwrap());
            }
        }
    }
    out
}

/// `a/b.rs` → `a::b`, `a/mod.rs` → `a`, `lib.rs` → `` (the crate root).
fn module_of(rel: &str) -> String {
    let rel = rel.trim_end_matches(".rs");
    let rel = rel.strip_suffix("/mod").unwrap_or(rel);
    if rel == "lib" {
        String::new()
    } else {
        rel.replace('/', "::")
    }
}

/// `text` without comments, string and char literals (each replaced by a space), and without
/// the items that follow `#[cfg(test)]`.
fn code_of(text: &str) -> String {
    let b: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == '/' && b.get(i + 1) == Some(&'/') {
            while i < b.len() && b[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && b.get(i + 1) == Some(&'*') {
            i += 2;
            while i + 1 < b.len() && !(b[i] == '*' && b[i + 1] == '/') {
                i += 1;
            }
            i += 2;
        } else if c == 'r' && matches!(b.get(i + 1), Some('"') | Some('#')) {
            // A raw string r"…" or r#"…"#.
            let mut j = i + 1;
            let mut hashes = 0;
            while b.get(j) == Some(&'#') {
                hashes += 1;
                j += 1;
            }
            if b.get(j) != Some(&'"') {
                out.push(c);
                i += 1;
                continue;
            }
            j += 1;
            'raw: while j < b.len() {
                if b[j] == '"' && (0..hashes).all(|h| b.get(j + 1 + h) == Some(&'#')) {
                    j += 1 + hashes;
                    break 'raw;
                }
                j += 1;
            }
            out.push(' ');
            i = j;
        } else if c == '"' {
            i += 1;
            while i < b.len() && b[i] != '"' {
                if b[i] == '\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push(' ');
        } else if c == '\'' && b.get(i + 2) == Some(&'\'') {
            i += 3; // 'x'
            out.push(' ');
        } else if c == '\'' && b.get(i + 1) == Some(&'\\') {
            i += 2;
            while i < b.len() && b[i] != '\'' {
                i += 1;
            }
            i += 1;
            out.push(' ');
        } else {
            out.push(c);
            i += 1;
        }
    }
    strip_cfg_test(&out)
}

/// `code` without each `#[cfg(test)]` and the item after it (to its matching `}` or `;`).
fn strip_cfg_test(code: &str) -> String {
    let mut out = String::new();
    let mut rest = code;
    while let Some(k) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..k]);
        let after = &rest[k..];
        let (mut depth, mut end) = (0i32, after.len());
        for (j, ch) in after.char_indices() {
            match ch {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = j + 1;
                        break;
                    }
                }
                ';' if depth == 0 => {
                    end = j + 1;
                    break;
                }
                _ => {}
            }
        }
        rest = &after[end..];
    }
    out.push_str(rest);
    out
}

/// Every path of a `use` tree (`a::{b, c::{d, e as f}}` → `a::b`, `a::c::d`, `a::c::e`).
fn expand_use(tree: &str) -> Vec<String> {
    // One space between words, none around `::`, braces and commas.
    let mut t = tree.split_whitespace().collect::<Vec<_>>().join(" ");
    for p in ["::", "{", "}", ","] {
        t = t.replace(&format!(" {p}"), p).replace(&format!("{p} "), p);
    }
    fn go(prefix: &str, t: &str, out: &mut Vec<String>) {
        match t.find('{') {
            None => {
                let leaf = t.split(" as ").next().unwrap_or(t);
                out.push(format!("{prefix}{leaf}"));
            }
            Some(open) => {
                let head = format!("{prefix}{}", &t[..open]);
                let inner = &t[open + 1..t.rfind('}').unwrap_or(t.len())];
                let (mut depth, mut start) = (0, 0);
                for (j, ch) in inner.char_indices() {
                    match ch {
                        '{' => depth += 1,
                        '}' => depth -= 1,
                        ',' if depth == 0 => {
                            if !inner[start..j].is_empty() {
                                go(&head, &inner[start..j], out);
                            }
                            start = j + 1;
                        }
                        _ => {}
                    }
                }
                if !inner[start..].is_empty() {
                    go(&head, &inner[start..], out);
                }
            }
        }
    }
    let mut out = Vec::new();
    go("", &t, &mut out);
    out
}

/// Paths of `code` in `use` trees, and inline ones that start at `crate`, `super`, `self` or
/// one of `children` (the file's submodules).
fn paths_of(code: &str, children: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = code;
    // `use` trees (also `pub use`, `pub(crate) use`).
    let mut others = String::new();
    while let Some(k) = rest.find("use ") {
        let word_start = k == 0 || !rest[..k].ends_with(|c: char| c.is_alphanumeric() || c == '_');
        others.push_str(&rest[..k]);
        if !word_start {
            others.push_str("use ");
            rest = &rest[k + 4..];
            continue;
        }
        let end = rest[k..].find(';').map_or(rest.len(), |e| k + e);
        out.extend(expand_use(&rest[k + 4..end]));
        rest = &rest[end..];
    }
    others.push_str(rest);
    // Inline paths.
    let b = others.as_bytes();
    let roots = ["crate", "super", "self"]
        .iter()
        .map(|r| r.to_string())
        .chain(children.iter().cloned());
    for root in roots {
        let root = format!("{root}::");
        let mut from = 0;
        while let Some(k) = others[from..].find(&root) {
            let s = from + k;
            from = s + root.len();
            if s > 0 && (b[s - 1].is_ascii_alphanumeric() || b[s - 1] == b'_' || b[s - 1] == b':') {
                continue;
            }
            let mut e = s;
            while e < b.len() && (b[e].is_ascii_alphanumeric() || b[e] == b'_' || b[e] == b':') {
                e += 1;
            }
            out.push(others[s..e].trim_end_matches(':').to_owned());
        }
    }
    out
}

/// The module a path names from module `here` (the longest prefix that is a module).
fn resolve(path: &str, here: &str, mods: &BTreeSet<String>) -> Option<String> {
    let segs: Vec<&str> = path.split("::").filter(|s| !s.is_empty()).collect();
    let mut base: Vec<String> = Vec::new();
    let mut i = 0;
    match segs.first().copied() {
        Some("crate") => i = 1,
        Some("self") | Some("super") => {
            base = here
                .split("::")
                .filter(|s| !s.is_empty())
                .map(str::to_owned)
                .collect();
            // A file's own module is `self`; `super` is its parent module.
            while let Some(&s) = segs.get(i) {
                match s {
                    "self" => {}
                    "super" => {
                        base.pop();
                    }
                    _ => break,
                }
                i += 1;
            }
        }
        // `child::…`: a submodule of this one (2018 paths), else an external crate.
        Some(first) => {
            base = here
                .split("::")
                .filter(|s| !s.is_empty())
                .map(str::to_owned)
                .collect();
            base.push(first.to_owned());
            if !mods.contains(&base.join("::")) {
                return None;
            }
            base.pop();
        }
        None => return None,
    }
    let mut full = base;
    full.extend(segs[i..].iter().map(|s| s.to_string()));
    (1..=full.len())
        .rev()
        .map(|n| full[..n].join("::"))
        .find(|m| mods.contains(m))
}

/// The import graph: module → the modules it imports.
fn graph(files: &BTreeMap<String, String>) -> BTreeMap<String, BTreeSet<String>> {
    let mods: BTreeSet<String> = files.keys().cloned().collect();
    files
        .iter()
        .map(|(m, text)| {
            let code = code_of(text);
            let prefix = if m.is_empty() {
                String::new()
            } else {
                format!("{m}::")
            };
            let children: Vec<String> = mods
                .iter()
                .filter_map(|c| c.strip_prefix(&prefix))
                .filter(|c| !c.is_empty() && !c.contains("::"))
                .map(str::to_owned)
                .collect();
            let deps = paths_of(&code, &children)
                .iter()
                .filter_map(|p| resolve(p, m, &mods))
                .filter(|d| d != m && !d.is_empty())
                .collect();
            (m.clone(), deps)
        })
        .collect()
}

/// Every cycle's files (one list a strongly connected component of more than one module).
fn cycles(g: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    // Tarjan's strongly connected components.
    struct T<'a> {
        g: &'a BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on: BTreeSet<&'a str>,
        out: Vec<Vec<String>>,
    }
    fn visit<'a>(t: &mut T<'a>, v: &'a str) {
        let n = t.index.len();
        t.index.insert(v, n);
        t.low.insert(v, n);
        t.stack.push(v);
        t.on.insert(v);
        for w in t.g.get(v).into_iter().flatten() {
            let w = w.as_str();
            if !t.g.contains_key(w) {
                continue;
            }
            if !t.index.contains_key(w) {
                visit(t, w);
                let l = t.low[v].min(t.low[w]);
                t.low.insert(v, l);
            } else if t.on.contains(w) {
                let l = t.low[v].min(t.index[w]);
                t.low.insert(v, l);
            }
        }
        if t.low[v] == t.index[v] {
            let mut c = Vec::new();
            while let Some(w) = t.stack.pop() {
                t.on.remove(w);
                c.push(w.to_owned());
                if w == v {
                    break;
                }
            }
            if c.len() > 1 {
                c.sort();
                t.out.push(c);
            }
        }
    }
    let mut t = T {
        g,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in g.keys() {
        if !t.index.contains_key(v.as_str()) {
            visit(&mut t, v);
        }
    }
    t.out
}

fn top(m: &str) -> &str {
    m.split("::").next().unwrap_or(m)
}

/// Every import that breaks the layering, as "importer → imported".
fn layering_violations(g: &BTreeMap<String, BTreeSet<String>>) -> Vec<String> {
    let layer = |m: &str| match top(m) {
        t if APPLICATIONS.contains(&t) => 2,
        "config" => 1,
        "" => 3, // the crate root declares every module
        _ => 0,
    };
    let mut out = Vec::new();
    for (m, deps) in g {
        for d in deps {
            if layer(d) > layer(m) && layer(m) != 3 {
                out.push(format!("{m} → {d}"));
            }
        }
    }
    out
}

fn report(files: &BTreeMap<String, String>) -> (Vec<Vec<String>>, Vec<String>) {
    let g = graph(files);
    (cycles(&g), layering_violations(&g))
}

#[test]
fn the_library_imports_flow_one_way_without_cycles() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src");
    let files = modules(&src);
    assert!(files.len() > 50, "read only {} files", files.len());
    let g = graph(&files);
    let edges: usize = g.values().map(BTreeSet::len).sum();
    assert!(
        edges > 100,
        "only {edges} imports found: the reader is broken"
    );
    let (cycles, violations) = report(&files);
    let show = |c: &Vec<String>| {
        let mut s = String::new();
        for m in c {
            let deps: Vec<&str> = g[m]
                .iter()
                .filter(|d| c.contains(d))
                .map(String::as_str)
                .collect();
            s.push_str(&format!("\n    {m} → {}", deps.join(", ")));
        }
        s
    };
    assert!(
        cycles.is_empty() && violations.is_empty(),
        "import cycles:{}\nlayering violations (domain → config/applications, config → \
         applications):\n  {}",
        cycles.iter().map(show).collect::<String>(),
        violations.join("\n  ")
    );
}

#[test]
fn the_reader_sees_use_trees_inline_paths_and_super() {
    let code = code_of(
        "use crate::a::{b::C, d::{E, F as G}};\n// use crate::zz::Y;\nfn f() { crate::h::i(); \
         let s = \"crate::q::r\"; super::k::L; }\n#[cfg(test)]\nmod tests { use crate::t::U; }\n",
    );
    let mut p = paths_of(&code, &[]);
    p.sort();
    assert_eq!(
        p,
        [
            "crate::a::b::C",
            "crate::a::d::E",
            "crate::a::d::F",
            "crate::h::i",
            "super::k::L"
        ]
    );
}

#[test]
fn a_cycle_and_a_domain_import_of_config_are_reported() {
    // Self-test: the comparator must fail on a tree that breaks both rules.
    let files: BTreeMap<String, String> = [
        ("", "pub mod config; pub mod optics; pub mod scene;"),
        ("config", "use crate::optics::Camera;"),
        ("optics", "use crate::scene::Star; pub struct Camera;"),
        ("scene", "use crate::config::Config; pub struct Star;"),
    ]
    .iter()
    .map(|(m, t)| (m.to_string(), t.to_string()))
    .collect();
    let (cycles, violations) = report(&files);
    assert_eq!(cycles, [vec!["config", "optics", "scene"]]);
    assert_eq!(violations, ["scene → config"]);
    // …and passes once the domain stops importing config.
    let mut fixed = files.clone();
    fixed.insert("scene".into(), "pub struct Star;".into());
    let (cycles, violations) = report(&fixed);
    assert!(cycles.is_empty() && violations.is_empty());
}

/// The inline `crate::a::b…` paths of `code` (two segments or more after `crate`, outside
/// `use` items): a file's dependencies belong in its `use` block, where they are read at its
/// top.
fn inline_paths(code: &str) -> Vec<String> {
    let b = code.as_bytes();
    let ident = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
    // Brace depth at each byte: a `use` item counts only at a module's top (depth 0; a `use`
    // inside a function body is one more place to read a file's dependencies from).
    let mut depth = Vec::with_capacity(b.len());
    let mut d = 0i32;
    for &c in b {
        depth.push(d);
        match c {
            b'{' => d += 1,
            b'}' => d -= 1,
            _ => {}
        }
    }
    // The byte ranges of `use …;` items.
    let mut uses = Vec::new();
    let mut i = 0;
    while let Some(k) = code[i..].find("use ") {
        let at = i + k;
        if (at == 0 || !ident(b[at - 1])) && depth[at] == 0 {
            let end = code[at..].find(';').map_or(code.len(), |e| at + e);
            uses.push(at..end);
            i = end;
        } else {
            i = at + 4;
        }
    }
    let mut out = Vec::new();
    let mut i = 0;
    while let Some(k) = code[i..].find("crate::") {
        let at = i + k;
        i = at + 7;
        let after_dollar = at > 0 && b[at - 1] == b'$';
        if (at > 0 && ident(b[at - 1])) || after_dollar || uses.iter().any(|r| r.contains(&at)) {
            continue;
        }
        let mut end = at + 7;
        while end < b.len() && (ident(b[end]) || code[end..].starts_with("::")) {
            end += if b[end] == b':' { 2 } else { 1 };
        }
        let path = code[at..end].trim_end_matches(':');
        if path.matches("::").count() >= 2 {
            out.push(path.to_owned());
        }
    }
    out
}

#[test]
fn library_files_name_their_dependencies_in_use_blocks() {
    // Self-test: the reader finds an inline path and leaves use trees and one-segment paths.
    let probe = code_of(
        "use crate::a::{b::C, d::E};\npub use crate::f::G;\nfn f() { crate::h::i(); \
         crate::BUILD_ID; let s = \"crate::q::r\"; use crate::j::K; }\n",
    );
    assert_eq!(inline_paths(&probe), ["crate::h::i", "crate::j::K"]);
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src");
    let found: Vec<String> = modules(&src)
        .iter()
        .flat_map(|(m, text)| {
            inline_paths(&code_of(text))
                .into_iter()
                .map(move |p| format!("{m}: {p}"))
        })
        .collect();
    assert!(
        found.is_empty(),
        "inline paths (move them into the file's use block):\n  {}",
        found.join("\n  ")
    );
}
