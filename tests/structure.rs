//! The code's shape as ARCHITECTURE.md states it, checked on the sources: no module of
//! `src/` over 400 lines, no function outside tests over 100 lines in any crate, and no
//! module importing (through `crate::`) a module that imports it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The source roots: the binary's and each crate's.
fn roots() -> Vec<PathBuf> {
    let mut r = vec![root().join("src")];
    for e in std::fs::read_dir(root().join("crates")).unwrap() {
        let p = e.unwrap().path().join("src");
        if p.is_dir() {
            r.push(p);
        }
    }
    r.sort();
    r
}

/// A file's text before its `#[cfg(test)]` module (tests may be long).
fn code(p: &Path) -> String {
    let s = std::fs::read_to_string(p).unwrap();
    match s.find("\n#[cfg(test)]") {
        Some(i) => s[..i].to_string(),
        None => s,
    }
}

#[test]
fn no_module_of_the_binary_is_over_400_lines() {
    let mut files = Vec::new();
    rust_files(&root().join("src"), &mut files);
    let big: Vec<String> = files
        .iter()
        .map(|f| (f, std::fs::read_to_string(f).unwrap().lines().count()))
        .filter(|(_, n)| *n > 400)
        .map(|(f, n)| format!("{} ({n} lines)", f.display()))
        .collect();
    assert!(big.is_empty(), "{big:?}");
}

/// The functions of `text` with their length in lines (from the `fn` line to its closing
/// brace; braces inside strings and chars are rare enough in this code to count).
fn functions(text: &str) -> Vec<(String, usize)> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        let t = l.trim_start();
        let t = t.strip_prefix("pub(crate) ").or_else(|| t.strip_prefix("pub(super) ")).unwrap_or(t);
        let t = t.strip_prefix("pub ").unwrap_or(t);
        let t = t.strip_prefix("async ").unwrap_or(t);
        let t = t.strip_prefix("const ").unwrap_or(t);
        let Some(rest) = t.strip_prefix("fn ") else { continue };
        let name: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
        let (mut depth, mut started) = (0i64, false);
        for (j, m) in lines.iter().enumerate().skip(i) {
            if !started && m.trim_end().ends_with(';') && !m.contains('{') {
                break; // a declaration without a body
            }
            for c in m.chars() {
                match c {
                    '{' => {
                        depth += 1;
                        started = true;
                    }
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            if started && depth == 0 {
                out.push((name.clone(), j - i + 1));
                break;
            }
        }
    }
    out
}

#[test]
fn no_function_outside_tests_is_over_100_lines() {
    let mut long = Vec::new();
    for r in roots() {
        let mut files = Vec::new();
        rust_files(&r, &mut files);
        for f in files.iter().filter(|f| !f.ends_with("tests.rs")) {
            for (name, n) in functions(&code(f)) {
                if n > 100 {
                    long.push(format!("{}: {name} ({n} lines)", f.display()));
                }
            }
        }
    }
    assert!(long.is_empty(), "{long:#?}");
    // the counter itself: a function of 3 lines is 3 lines
    assert_eq!(functions("fn a() {\n    1\n}\n"), vec![("a".to_string(), 3)]);
}

/// A module's path in its crate (`campaign::worker`) from its file.
fn module_of(root: &Path, f: &Path) -> String {
    let rel = f.strip_prefix(root).unwrap().with_extension("");
    let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    if matches!(parts.last().map(String::as_str), Some("mod" | "lib" | "main")) {
        parts.pop();
    }
    parts.join("::")
}

#[test]
fn no_module_imports_one_that_imports_it() {
    for r in roots() {
        let mut files = Vec::new();
        rust_files(&r, &mut files);
        let modules: BTreeMap<String, PathBuf> =
            files.iter().map(|f| (module_of(&r, f), f.clone())).collect();
        // edges between top-level modules (a module and its children are one)
        let top = |m: &str| m.split("::").next().unwrap_or("").to_string();
        let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (m, f) in &modules {
            let text = code(f);
            for (i, _) in text.match_indices("crate::") {
                let path: String = text[i + 7..]
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
                    .collect();
                let target = top(&path);
                if !target.is_empty() && modules.contains_key(&target) && target != top(m) {
                    edges.entry(top(m)).or_default().insert(target);
                }
            }
        }
        // a circle is a path back to where it started
        for start in edges.keys() {
            let mut stack = vec![vec![start.clone()]];
            let mut seen = BTreeSet::new();
            while let Some(path) = stack.pop() {
                let last = path.last().unwrap();
                for next in edges.get(last).into_iter().flatten() {
                    assert!(next != start, "{}: {} -> {start}", r.display(), path.join(" -> "));
                    if seen.insert(next.clone()) {
                        let mut p = path.clone();
                        p.push(next.clone());
                        stack.push(p);
                    }
                }
            }
        }
    }
}

/// Every multiversioned loop's AVX2 clone is compiled with FMA: `x86_64+avx2` alone does not
/// imply it, and then each `f64::mul_add` is a call to a software fma (20 times slower
/// kernel sums on an AVX2 machine; docs/BENCH.md).
#[test]
fn every_avx2_clone_has_fma() {
    let mut bad = Vec::new();
    let mut clones = 0;
    for r in roots() {
        let mut files = Vec::new();
        rust_files(&r, &mut files);
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            for (i, line) in text.lines().enumerate() {
                for target in line.split('"').filter(|t| t.starts_with("x86_64+") && t.contains("avx2")) {
                    clones += 1;
                    if !target.split('+').any(|x| x == "fma") {
                        bad.push(format!("{}:{}: {target}", f.display(), i + 1));
                    }
                }
            }
        }
    }
    assert!(clones >= 4, "the multiversioned loops were not found ({clones})");
    assert!(bad.is_empty(), "AVX2 clones without FMA: {bad:#?}");
}

/// A metric or observable key is spelled as a string literal in at most two source files
/// outside sheet-core and the tests, and only in the modules that own the names:
/// `classify::metric` (a label's metrics), `runner::records` (the sample record, whose
/// keys are its field names) and `sweep::axis` (`phi_deg` is both a swept parameter and
/// an observable). Every other reader uses their constants or the record's fields, so a
/// renamed key is a compile error, not an empty column. The one-letter keys (`t`, `d`,
/// `b`, `k`) are left out: they are also plain axis labels and other quantities' output
/// fields (the plate's glide height `d`), which a text search cannot tell apart.
#[test]
fn a_metric_or_observable_key_is_spelled_only_where_it_is_owned() {
    const OWNERS: [&str; 3] =
        ["crates/classify/src/lib.rs", "crates/runner/src/records.rs", "crates/sweep/src/lib.rs"];
    let keys: BTreeSet<&str> = classify::metric::ALL
        .iter()
        .chain(runner::SampleRecord::NAMES)
        .copied()
        .filter(|k| k.len() > 1)
        .collect();
    assert!(keys.len() > 40 && keys.contains("v_sed") && keys.contains("d_s"), "{keys:?}");
    let mut spelled: BTreeMap<&str, Vec<String>> = BTreeMap::new();
    for r in roots().into_iter().filter(|r| !r.starts_with(root().join("crates/sheet-core"))) {
        let mut files = Vec::new();
        rust_files(&r, &mut files);
        for f in files.iter().filter(|f| !f.ends_with("tests.rs")) {
            let text = code(f);
            let name = f.strip_prefix(root()).unwrap().display().to_string();
            for k in &keys {
                if text.contains(&format!("\"{k}\"")) {
                    spelled.entry(k).or_default().push(name.clone());
                }
            }
        }
    }
    let bad: Vec<String> = spelled
        .iter()
        .filter(|(_, files)| files.len() > 2 || files.iter().any(|f| !OWNERS.contains(&f.as_str())))
        .map(|(k, files)| format!("{k}: {files:?}"))
        .collect();
    assert!(spelled.contains_key("d_s"), "the metric module was not read: {spelled:?}");
    assert!(bad.is_empty(), "keys spelled outside their owners: {bad:#?}");
}
