//! Every citation of a document resolves inside the repository.
//!
//! The code, tests, benchmarks, configurations and documents cite the docs as `docs/FILE.md`
//! followed by section numbers (`§5`, `§4.3-§4.5`, `§3, §4`); inside `docs/` a bare `FILE.md §N`
//! and markdown links `[..](FILE.md#anchor)` or `[..](#anchor)` do the same. This test scans
//! `src/`, `tests/`, `benches/`, `configs/`, `docs/`, `README.md`, `BENCHMARKS.md` and
//! `EXPERIMENTS.md` and fails, naming the file and line, if a cited document does not exist, if
//! it has no numbered heading (`## 5.`, `### 4.3`) for a cited section, or if a link's anchor
//! matches no heading. The unit tests at the end feed it wrong citations, so it can fail.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// What a document offers to cite: its numbered sections and its heading anchors.
#[derive(Default)]
struct Doc {
    sections: BTreeSet<String>,
    anchors: BTreeSet<String>,
}

/// The documents of `docs/`, by file name.
type Docs = BTreeMap<String, Doc>;

/// GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens.
fn slug(title: &str) -> String {
    title
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || *c == ' ' || *c == '-' || *c == '_')
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// A section number at the start of `s` ("4", "4.3"), without a trailing dot.
fn number(s: &str) -> Option<(String, usize)> {
    let b = s.as_bytes();
    let mut end = 0;
    loop {
        let start = end;
        while end < b.len() && b[end].is_ascii_digit() {
            end += 1;
        }
        if end == start {
            // No digits after a dot: the dot ends a sentence.
            end = start.saturating_sub(1);
            break;
        }
        if end + 1 < b.len() && b[end] == b'.' && b[end + 1].is_ascii_digit() {
            end += 1;
            continue;
        }
        break;
    }
    (end > 0).then(|| (s[..end].to_string(), end))
}

/// The numbered sections and anchors of one markdown text (headings in code fences skipped).
fn parse_doc(text: &str) -> Doc {
    let mut doc = Doc::default();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced || !line.starts_with('#') {
            continue;
        }
        let title = line.trim_start_matches('#');
        if !title.starts_with(' ') {
            continue;
        }
        doc.anchors.insert(slug(title));
        if let Some((n, _)) = number(title.trim_start()) {
            doc.sections.insert(n);
        }
    }
    doc
}

/// Whether `c` may be part of a document's file name.
fn name_char(c: u8) -> bool {
    c.is_ascii_lowercase() || c.is_ascii_digit() || c == b'_' || c == b'-'
}

/// Problems with the citations in `text` (a file under `dir`, for relative links), one per
/// line: `line N: what`.
fn check_text(text: &str, in_docs: bool, docs: &Docs) -> Vec<String> {
    let mut problems = Vec::new();
    let line_of = |at: usize| text[..at].matches('\n').count() + 1;
    let b = text.as_bytes();

    // Section citations: [docs/]NAME.md followed by §N items.
    let mut from = 0;
    while let Some(i) = text[from..].find(".md") {
        let at = from + i;
        from = at + 3;
        let mut start = at;
        while start > 0 && name_char(b[start - 1]) {
            start -= 1;
        }
        if start == at {
            continue;
        }
        let name = format!("{}.md", &text[start..at]);
        let prefixed = text[..start].ends_with("docs/");
        // Any § citations that follow, across separators and comment markers.
        let mut cited = Vec::new();
        let mut j = at + 3;
        loop {
            let mut k = j;
            loop {
                let rest = &text[k..];
                if let Some(c) = rest.chars().next()
                    && " \t\n,-/!#".contains(c)
                {
                    k += c.len_utf8();
                } else if rest.starts_with("and ") {
                    k += 4;
                } else {
                    break;
                }
            }
            match text[k..].strip_prefix('§').and_then(number) {
                Some((n, len)) => {
                    cited.push(n);
                    j = k + '§'.len_utf8() + len;
                }
                None => break,
            }
        }
        let line = line_of(at);
        if name == "quadrotor-model.md" || name == "flight-protocol.md" {
            problems.push(format!(
                "line {line}: {name} is not in the repository (docs/model.md, docs/protocol.md)"
            ));
            continue;
        }
        if !prefixed && !in_docs {
            let section_word = text[at + 3..].trim_start().starts_with("section");
            if !cited.is_empty() || section_word {
                problems.push(format!("line {line}: cite a section as docs/{name} §N"));
            }
            continue;
        }
        if !prefixed && cited.is_empty() {
            // A plain mention inside docs/ (its links are checked below).
            continue;
        }
        let Some(doc) = docs.get(&name) else {
            problems.push(format!("line {line}: docs/{name} does not exist"));
            continue;
        };
        for n in cited {
            if !doc.sections.contains(&n) {
                problems.push(format!("line {line}: docs/{name} has no section {n}"));
            }
        }
    }

    // Markdown links inside docs/: (FILE.md#anchor) and (#anchor).
    if in_docs {
        let mut from = 0;
        while let Some(i) = text[from..].find("](") {
            let at = from + i + 2;
            from = at;
            let Some(end) = text[at..].find(')') else {
                break;
            };
            let target = &text[at..at + end];
            if target.contains("://") {
                continue;
            }
            let (file, anchor) = match target.split_once('#') {
                Some((f, a)) => (f, Some(a)),
                None => (target, None),
            };
            if !file.ends_with(".md") && !file.is_empty() {
                continue;
            }
            let line = line_of(at);
            let name = if file.is_empty() { "" } else { file };
            if name.contains('/') {
                continue;
            }
            let doc = if name.is_empty() {
                docs.get("\u{0}self")
            } else {
                docs.get(name)
            };
            let Some(doc) = doc else {
                problems.push(format!("line {line}: link to missing docs/{name}"));
                continue;
            };
            if let Some(a) = anchor
                && !doc.anchors.contains(a)
            {
                problems.push(format!(
                    "line {line}: no heading with anchor #{a} in {target}"
                ));
            }
        }
    }
    problems
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn load_docs(dir: &Path) -> Docs {
    let mut docs = Docs::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "md") {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            docs.insert(name, parse_doc(&std::fs::read_to_string(&p).unwrap()));
        }
    }
    docs
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd {
        let p = e.unwrap().path();
        if p.is_dir() {
            walk(&p, out);
        } else if p
            .extension()
            .is_some_and(|x| ["rs", "md", "toml", "py", "txt"].iter().any(|e| x == *e))
        {
            out.push(p);
        }
    }
}

#[test]
fn every_citation_of_the_docs_resolves() {
    let root = root();
    let docs = load_docs(&root.join("docs"));
    for needed in ["method.md", "model.md", "protocol.md"] {
        assert!(
            docs.get(needed).is_some_and(|d| !d.sections.is_empty()),
            "docs/{needed} exists with numbered sections"
        );
    }
    let mut files = Vec::new();
    for d in ["src", "tests", "benches", "configs", "docs"] {
        walk(&root.join(d), &mut files);
    }
    for f in ["README.md", "BENCHMARKS.md", "EXPERIMENTS.md"] {
        files.push(root.join(f));
    }
    let mut problems = Vec::new();
    let mut citations = 0;
    for f in &files {
        if f.ends_with("tests/docs_refs.rs") {
            // Its unit tests hold wrong citations on purpose.
            continue;
        }
        let text = std::fs::read_to_string(f).unwrap();
        citations += text.matches("docs/").count();
        let in_docs = f.parent() == Some(&root.join("docs"));
        let mut docs_here = Docs::new();
        let docs = if in_docs {
            // `(#anchor)` is a link into the file itself.
            for (k, v) in &docs {
                docs_here.insert(
                    k.clone(),
                    Doc {
                        sections: v.sections.clone(),
                        anchors: v.anchors.clone(),
                    },
                );
            }
            docs_here.insert("\u{0}self".into(), parse_doc(&text));
            &docs_here
        } else {
            &docs
        };
        for p in check_text(&text, in_docs, docs) {
            problems.push(format!("{}: {p}", f.strip_prefix(&root).unwrap().display()));
        }
    }
    assert!(citations > 50, "the scan saw the citations ({citations})");
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// A small set of documents for the unit tests.
fn fixture() -> Docs {
    let mut docs = Docs::new();
    docs.insert(
        "method.md".into(),
        parse_doc("# T\n## 1. One\n### 1.1 Sub part\n## 5. Five\n```\n## 9. Fenced\n```\n"),
    );
    docs
}

#[test]
fn headings_give_sections_and_anchors() {
    let d = &fixture()["method.md"];
    let s: Vec<&str> = d.sections.iter().map(String::as_str).collect();
    assert_eq!(s, ["1", "1.1", "5"]);
    assert!(d.anchors.contains("11-sub-part"));
    assert!(d.anchors.contains("1-one"));
    assert_eq!(
        slug(" 5.1 The watcher's `PID`: a test"),
        "51-the-watchers-pid-a-test"
    );
}

#[test]
fn good_citations_pass() {
    let docs = fixture();
    let good = "//! As docs/method.md §1.1 and §5, docs/method.md §1-§5, (docs/method.md\n//! §1).\n\
                docs/method.md §5's rule. docs/method.md §1.1. See docs/method.md.";
    assert_eq!(check_text(good, false, &docs), Vec::<String>::new());
    // Other files are not citations.
    assert!(check_text("see BENCHMARKS.md and README.md", false, &docs).is_empty());
}

#[test]
fn wrong_citations_fail() {
    let docs = fixture();
    let cases = [
        ("docs/method.md §9", "no section 9"),
        ("docs/method.md §1.2", "no section 1.2"),
        ("docs/method.md §1-§7", "no section 7"),
        ("docs/method.md §1, §5 and §6", "no section 6"),
        ("docs/method.md\n/// §2", "no section 2"),
        ("docs/nosuch.md §1", "docs/nosuch.md does not exist"),
        ("docs/nosuch.md", "docs/nosuch.md does not exist"),
        ("(method.md section 5)", "cite a section as docs/method.md"),
        ("method.md §5", "cite a section as docs/method.md"),
        ("(`quadrotor-model.md` section 4)", "not in the repository"),
        ("flight-protocol.md", "not in the repository"),
    ];
    for (text, want) in cases {
        let p = check_text(text, false, &docs);
        assert!(
            p.len() == 1 && p[0].contains(want),
            "{text:?}: {p:?}, want {want:?}"
        );
    }
}

#[test]
fn wrong_links_in_docs_fail() {
    let mut docs = fixture();
    docs.insert("\u{0}self".into(), parse_doc("## 2. Here\n"));
    let ok = "[a](method.md#11-sub-part) [b](#2-here) [c](method.md) [d](https://x.md#y) \
              method.md §5";
    assert_eq!(check_text(ok, true, &docs), Vec::<String>::new());
    let p = check_text("[a](method.md#sub-part)", true, &docs);
    assert!(p.len() == 1 && p[0].contains("#sub-part"), "{p:?}");
    let p = check_text("[b](#3-there)", true, &docs);
    assert!(p.len() == 1 && p[0].contains("#3-there"), "{p:?}");
    let p = check_text("[c](gone.md)", true, &docs);
    assert!(
        p.len() == 1 && p[0].contains("missing docs/gone.md"),
        "{p:?}"
    );
    let p = check_text("see method.md §8", true, &docs);
    assert!(p.len() == 1 && p[0].contains("no section 8"), "{p:?}");
}
