//! The module map of `src/lib.rs` and the README's layout table stay true.
//!
//! * `src/lib.rs` lists the modules bottom to top; every `crate::NAME` path in the code of
//!   `src/` (comments and `#[cfg(test)]` items left out: a unit test may drive its module
//!   through higher ones) must name a module listed before the one it is in.
//! * Every `pub mod` of `src/lib.rs` is in that list exactly once, and in the first column of
//!   the README's layout table; every module named there exists.
//! * No module doc says what it "Touches": those lines went stale, and the map above replaced
//!   them.
//!
//! The unit tests at the end feed the checks a wrong map, so they can fail.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The modules of the layer list in `lib.rs`'s doc, in order: every [`name`] of the bullets.
fn layer_order(lib: &str) -> Vec<String> {
    let mut order = Vec::new();
    let mut in_list = false;
    for line in lib.lines() {
        let Some(doc) = line.strip_prefix("//!") else {
            break;
        };
        let doc = doc.trim_start();
        if doc.starts_with("* ") {
            in_list = true;
        } else if doc.is_empty() && in_list {
            break;
        }
        if !in_list {
            continue;
        }
        order.extend(between(doc, "[`", "`]"));
    }
    order
}

/// Every piece of `text` between an `open` and the next `close`, in order.
fn between(text: &str, open: &str, close: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find(open) {
        let after = &rest[i + open.len()..];
        let Some(j) = after.find(close) else { break };
        out.push(after[..j].to_string());
        rest = &after[j + close.len()..];
    }
    out
}

/// The `pub mod NAME;` lines of `lib.rs`.
fn lib_modules(lib: &str) -> Vec<String> {
    lib.lines()
        .filter_map(|l| l.strip_prefix("pub mod "))
        .map(|l| l.trim_end_matches(';').to_string())
        .collect()
}

/// The crate root's re-exports, `pub use MODULE::{A, B};` in `lib.rs`: item -> module.
fn root_reexports(lib: &str) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    for line in lib.lines() {
        let Some(rest) = line.strip_prefix("pub use ") else {
            continue;
        };
        let Some((module, items)) = rest.trim_end_matches(';').split_once("::") else {
            continue;
        };
        for item in items.trim_matches(|c| c == '{' || c == '}').split(',') {
            map.insert(item.trim().to_string(), module.to_string());
        }
    }
    map
}

/// The `crate::NAME` paths in the code (not the comments) of one file, with line numbers.
fn crate_paths(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let code = line.trim_start();
        if code.starts_with("//") {
            continue;
        }
        let code = match code.find("//") {
            Some(j) => &code[..j],
            None => code,
        };
        let mut rest = code;
        while let Some(j) = rest.find("crate::") {
            let after = &rest[j + "crate::".len()..];
            let name: String = after
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if !name.is_empty() {
                out.push((i + 1, name.clone()));
            }
            rest = &after[name.len()..];
        }
    }
    out
}

/// The top-level module a file under `src/` belongs to (`rl/ac.rs` -> `rl`).
fn module_of(rel: &Path) -> String {
    let first = rel
        .components()
        .next()
        .unwrap()
        .as_os_str()
        .to_string_lossy();
    first.trim_end_matches(".rs").to_string()
}

/// `text` with every `#[cfg(test)]` item blanked out (its lines kept, so line numbers hold):
/// from the attribute to the brace that closes the item's first `{`.
fn without_test_items(text: &str) -> String {
    let mut out = text.to_string();
    let mut from = 0;
    while let Some(at) = out[from..].find("#[cfg(test)]").map(|i| i + from) {
        let Some(open) = out[at..].find('{').map(|i| i + at) else {
            break;
        };
        let mut depth = 0usize;
        let mut end = out.len();
        for (i, c) in out[open..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + i + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        // Same byte length (a multi-byte character becomes as many spaces).
        let blank: String = out[at..end]
            .chars()
            .map(|c| {
                if c == '\n' {
                    "\n".to_string()
                } else {
                    " ".repeat(c.len_utf8())
                }
            })
            .collect();
        out.replace_range(at..end, &blank);
        from = end;
    }
    out
}

/// Problems with the imports of `files` ((path, module, text)) against `order`; a path to a
/// re-export of the crate root (`crate::Result`) counts as a path to its module.
fn import_problems(
    order: &[String],
    reexports: &BTreeMap<String, String>,
    files: &[(String, String, String)],
) -> Vec<String> {
    let pos: BTreeMap<&str, usize> = order
        .iter()
        .enumerate()
        .map(|(i, m)| (m.as_str(), i))
        .collect();
    let mut problems = Vec::new();
    for (path, module, text) in files {
        let Some(&me) = pos.get(module.as_str()) else {
            problems.push(format!("{path}: module {module} is not in the map"));
            continue;
        };
        for (line, target) in crate_paths(text) {
            let target = reexports.get(&target).cloned().unwrap_or(target);
            if target == *module {
                continue;
            }
            match pos.get(target.as_str()) {
                None => problems.push(format!("{path}:{line}: crate::{target} is not in the map")),
                Some(&t) if t > me => problems.push(format!(
                    "{path}:{line}: {module} imports {target}, which the map lists above it"
                )),
                Some(_) => {}
            }
        }
    }
    problems
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            walk(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// (path, module, text) of every file of a top-level module (not lib.rs or main.rs).
fn source_files() -> Vec<(String, String, String)> {
    let src = root().join("src");
    let mut paths = Vec::new();
    walk(&src, &mut paths);
    paths
        .into_iter()
        .filter_map(|p| {
            let rel = p.strip_prefix(&src).unwrap().to_path_buf();
            if rel == Path::new("lib.rs") || rel == Path::new("main.rs") {
                return None;
            }
            let text = without_test_items(&read(&p));
            Some((rel.display().to_string(), module_of(&rel), text))
        })
        .collect()
}

#[test]
fn every_module_imports_only_modules_listed_before_it() {
    let lib = read(&root().join("src/lib.rs"));
    let order = layer_order(&lib);
    let mut sorted_order = order.clone();
    sorted_order.sort();
    let mut modules = lib_modules(&lib);
    modules.sort();
    assert_eq!(
        sorted_order, modules,
        "lib.rs's layer list names every `pub mod` exactly once"
    );
    let files = source_files();
    assert!(files.len() > 50, "the scan saw the sources");
    let problems = import_problems(&order, &root_reexports(&lib), &files);
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// The first column of the README's layout table: every `name` in it.
fn readme_layout(readme: &str) -> Vec<String> {
    let start = readme
        .find("## Layout")
        .expect("README has a Layout section");
    let mut names = Vec::new();
    for line in readme[start..].lines().skip(1) {
        if line.starts_with("## ") {
            break;
        }
        let Some(row) = line.strip_prefix('|') else {
            continue;
        };
        let first = row.split('|').next().unwrap_or("");
        names.extend(between(first, "`", "`"));
    }
    names
}

/// Whether `a::b::c` is a module of the crate (a file or a folder under `src/`).
fn module_exists(name: &str) -> bool {
    let rel: PathBuf = name.split("::").collect();
    let src = root().join("src");
    src.join(&rel).with_extension("rs").is_file() || src.join(&rel).join("mod.rs").is_file()
}

#[test]
fn the_readme_layout_table_lists_every_module() {
    let lib = read(&root().join("src/lib.rs"));
    let readme = read(&root().join("README.md"));
    let names = readme_layout(&readme);
    for m in lib_modules(&lib) {
        assert!(names.contains(&m), "README's layout table lists module {m}");
    }
    for n in &names {
        assert!(
            module_exists(n),
            "README's layout table names {n}, which is no module"
        );
    }
}

#[test]
fn no_module_doc_lists_what_it_touches() {
    let stale: Vec<String> = source_files()
        .iter()
        .filter(|(_, _, text)| {
            text.lines()
                .take_while(|l| l.starts_with("//!"))
                .any(|l| l.contains("Touches"))
        })
        .map(|(p, _, _)| p.clone())
        .collect();
    assert!(
        stale.is_empty(),
        "module docs with a Touches line: {stale:?}"
    );
}

#[test]
fn the_checks_catch_a_wrong_map() {
    let lib = "//! Top.\n//!\n//! * low: [`a`], [`b`] (uses [`a`]);\n//! * high: [`c`].\n//!\n\
               //! After the list: [`not_a_layer`].\n\npub mod a;\npub mod b;\npub mod c;\n";
    let order = layer_order(lib);
    assert_eq!(order, ["a", "b", "a", "c"]);
    assert_eq!(lib_modules(lib), ["a", "b", "c"]);
    let order: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
    let file = |p: &str, m: &str, t: &str| (p.to_string(), m.to_string(), t.to_string());
    let good = [
        file("b.rs", "b", "use crate::a::X;\n// crate::c in a comment\n"),
        file(
            "c/mod.rs",
            "c",
            "use crate::b;\nlet x = crate::a::f(); // crate::c\n",
        ),
    ];
    let reexports = root_reexports("pub mod c;\npub use c::{Big, Small};\n");
    assert_eq!(reexports.get("Small").map(String::as_str), Some("c"));
    assert!(import_problems(&order, &reexports, &good).is_empty());
    let bad = [file("a.rs", "a", "fn f() { crate::c::g() }\n")];
    let p = import_problems(&order, &reexports, &bad);
    assert!(p.len() == 1 && p[0].contains("a imports c"), "{p:?}");
    let bad = [file("b.rs", "b", "fn f() -> crate::Big { todo!() }\n")];
    let p = import_problems(&order, &reexports, &bad);
    assert!(p.len() == 1 && p[0].contains("b imports c"), "{p:?}");
    let unknown = [file("b.rs", "b", "use crate::zz::Q;\n")];
    let p = import_problems(&order, &reexports, &unknown);
    assert!(
        p.len() == 1 && p[0].contains("crate::zz is not in the map"),
        "{p:?}"
    );
    // A unit test may reach up; the code after it may not.
    let t = "use crate::a;\n#[cfg(test)]\nmod tests {\n    fn f() { if x { crate::c::g() } }\n}\nfn h() { crate::c::k() }\n";
    let stripped = without_test_items(t);
    assert_eq!(stripped.lines().count(), t.lines().count());
    let p = import_problems(&order, &reexports, &[file("b.rs", "b", &stripped)]);
    assert!(
        p.len() == 1 && p[0].contains("b.rs:6: b imports c"),
        "{p:?}"
    );
    assert_eq!(module_of(Path::new("rl/ac.rs")), "rl");
    assert!(module_exists("rl::ac") && module_exists("fly::px4") && !module_exists("rl::nope"));
    let readme =
        "## Layout\n\n| module | what |\n|---|---|\n| `a`, `b::c` | x `not` |\n## Next\n| `d` |";
    assert_eq!(readme_layout(readme), ["a", "b::c"]);
}
