//! The layering of `src/` holds itself: ARCHITECTURE.md's module table lists the modules
//! bottom to top, and every `crate::…` path in the library's code (tests excepted) must
//! name its own module or one in a row below. The table is the one source: moving a module
//! means moving its row.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const MARKER: &str = "<!-- layering:";

/// The modules of ARCHITECTURE.md's table, bottom to top: module → rank.
fn ranks() -> BTreeMap<String, usize> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let start = text
        .find(MARKER)
        .expect("ARCHITECTURE.md has the layering marker");
    let mut ranks = BTreeMap::new();
    let mut rank = 0;
    for line in text[start..].lines().skip(1) {
        let line = line.trim();
        if !line.starts_with('|') {
            if ranks.is_empty() {
                continue;
            }
            break;
        }
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let Some(module) = cells.get(2) else { continue };
        if !module.starts_with('`') {
            continue; // the header and its rule
        }
        for name in module.split(',') {
            let name = name.trim().trim_matches('`');
            let name = name.trim_end_matches('/').trim_end_matches(".rs");
            ranks.insert(name.to_owned(), rank);
        }
        rank += 1;
    }
    ranks
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The top-level modules a line's code names through `crate::` (`crate::a::…` and the
/// names inside `crate::{a, b::…}`).
fn named_modules(code: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        // `tosc_crate::x` or `some_crate::x` is not this crate.
        let before = rest[..i].chars().next_back();
        rest = &rest[i + "crate::".len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue;
        }
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            for item in group[..end].split(',') {
                let name: String = item
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() {
                    out.push(name);
                }
            }
            continue;
        }
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        if !name.is_empty() {
            out.push(name);
        }
    }
    out
}

#[test]
fn imports_point_down_the_architecture_table() {
    let ranks = ranks();
    for m in ["base", "cloud", "geom", "pipeline", "app", "cli"] {
        assert!(
            ranks.contains_key(m),
            "ARCHITECTURE.md's table lacks `{m}/`"
        );
    }
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    let mut violations = Vec::new();
    let mut checked = 0;
    for file in &files {
        let rel = file.strip_prefix(&src).unwrap();
        // Unit tests may reach anywhere: `tests.rs` files and `tests/` folders.
        if rel.components().any(|c| c.as_os_str() == "tests")
            || rel.file_name().is_some_and(|f| f == "tests.rs")
        {
            continue;
        }
        let top = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_owned();
        let own = *ranks
            .get(&top)
            .unwrap_or_else(|| panic!("src/{top} has no row in ARCHITECTURE.md's module table"));
        let text = std::fs::read_to_string(file).unwrap();
        for (n, line) in text.lines().enumerate() {
            // A file's unit tests follow its `#[cfg(test)]` module: exempt from here on.
            if line.trim_start().starts_with("#[cfg(test)]") {
                break;
            }
            let code = line.split("//").next().unwrap_or_default();
            for name in named_modules(code) {
                checked += 1;
                let Some(&r) = ranks.get(&name) else {
                    violations.push(format!(
                        "src/{}:{}: crate::{name} is not in ARCHITECTURE.md's table",
                        rel.display(),
                        n + 1
                    ));
                    continue;
                };
                if r > own {
                    violations.push(format!(
                        "src/{}:{}: `{top}` imports `{name}`, which sits above it",
                        rel.display(),
                        n + 1
                    ));
                }
            }
        }
    }
    assert!(
        checked > 500,
        "only {checked} crate paths found: is the scan broken?"
    );
    assert!(
        violations.is_empty(),
        "{} imports point up the table:\n{}",
        violations.len(),
        violations.join("\n")
    );
}

#[test]
fn the_scanner_finds_grouped_and_plain_paths() {
    assert_eq!(
        named_modules("use crate::{cloud::PointCloud, geom};"),
        ["cloud", "geom"]
    );
    assert_eq!(named_modules("let k = crate::base::key_of(&[]);"), ["base"]);
    assert!(named_modules("use ort_crate::x;").is_empty());
}
