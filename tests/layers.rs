//! The source tree's layering rules, checked on the files themselves:
//! - no two files of one crate import each other, directly or in a loop (a file imports another
//!   when it names an item of that file's module through `crate::`, `super::`, `self::` or a
//!   child module's name; a `pub use` re-export is followed to the file that defines the item;
//!   `#[cfg(test)]` modules written inline are left out);
//! - no source file is longer than 1,000 lines;
//! - the docs, code and configs do not speak of development sessions or tracker issues.
//!
//! The parser is lexical (comments and string literals removed, `use` trees expanded), which is
//! enough for this code base's style; it errs towards finding an import, never towards missing
//! one.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The source without comments and with every string and char literal emptied.
fn strip(src: &str) -> String {
    let b = src.as_bytes();
    let mut out = String::with_capacity(src.len());
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i..].starts_with(b"/*") {
            let mut depth = 0;
            while i < b.len() {
                if b[i..].starts_with(b"/*") {
                    depth += 1;
                    i += 2;
                } else if b[i..].starts_with(b"*/") {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if b[i] == b'r'
            && (b[i + 1..].starts_with(b"#") || b[i + 1..].starts_with(b"\""))
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'))
        {
            // raw string r"..." / r#"..."#
            let mut j = i + 1;
            let mut hashes = 0;
            while j < b.len() && b[j] == b'#' {
                hashes += 1;
                j += 1;
            }
            if j < b.len() && b[j] == b'"' {
                let close: Vec<u8> = std::iter::once(b'"')
                    .chain(std::iter::repeat_n(b'#', hashes))
                    .collect();
                j += 1;
                while j < b.len() && !b[j..].starts_with(&close) {
                    j += 1;
                }
                i = j + close.len();
                out.push_str("\"\"");
            } else {
                out.push('r');
                i += 1;
            }
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i += 1;
            out.push_str("\"\"");
        } else if b[i] == b'\''
            && i + 2 < b.len()
            && (b[i + 2] == b'\'' || (b[i + 1] == b'\\' && b[i + 3..].contains(&b'\'')))
        {
            // a char literal ('a', '\n', '\''); lifetimes have no closing quote
            let mut j = i + 1;
            if b[j] == b'\\' {
                j += 2;
            } else {
                j += 1;
            }
            while j < b.len() && b[j] != b'\'' {
                j += 1;
            }
            i = j + 1;
            out.push_str("' '");
        } else {
            let ch = src[i..].chars().next().expect("in bounds");
            out.push(ch);
            i += ch.len_utf8();
        }
    }
    out
}

/// `s` without its inline `#[cfg(test)] mod name { ... }` blocks.
fn strip_test_modules(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    while let Some(k) = rest.find("#[cfg(test)]") {
        let after = &rest[k + "#[cfg(test)]".len()..];
        let t = after.trim_start();
        let t2 = t.strip_prefix("pub ").unwrap_or(t).trim_start();
        let is_inline_mod = t2.starts_with("mod ")
            && t2[4..]
                .trim_start()
                .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                .nth(1)
                .is_some()
            && {
                let head = &t2[..t2.find(['{', ';']).unwrap_or(t2.len())];
                t2[head.len()..].starts_with('{')
            };
        out.push_str(&rest[..k]);
        if !is_inline_mod {
            out.push_str("#[cfg(test)]");
            rest = after;
            continue;
        }
        let open = k
            + "#[cfg(test)]".len()
            + (after.len() - t2.len())
            + t2.find('{').expect("inline module");
        let mut depth = 0usize;
        let mut end = open;
        for (i, c) in rest[open..].char_indices() {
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
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

/// Expands a `use` tree (`a::{b, c::{d, e}}`, `x as y`, `*`) into paths.
fn expand(tree: &str) -> Vec<Vec<String>> {
    let mut parts = Vec::new();
    let (mut depth, mut start) = (0i32, 0);
    for (i, c) in tree.char_indices() {
        match c {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                parts.push(&tree[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    parts.push(&tree[start..]);
    let mut out = Vec::new();
    for p in parts.into_iter().map(str::trim).filter(|p| !p.is_empty()) {
        let segs = |s: &str| -> Vec<String> {
            s.split("::")
                .map(|x| x.split_whitespace().next().unwrap_or("").to_string())
                .filter(|x| !x.is_empty())
                .collect()
        };
        match p.find('{') {
            Some(b) => {
                let prefix = segs(&p[..b]);
                let inner = &p[b + 1..p.rfind('}').unwrap_or(p.len())];
                for sub in expand(inner) {
                    out.push(prefix.iter().cloned().chain(sub).collect());
                }
            }
            None => out.push(segs(p)),
        }
    }
    out
}

type Module = Vec<String>;

fn module_of(src: &Path, file: &Path) -> Module {
    let rel = file.strip_prefix(src).expect("under src");
    let mut segs: Vec<String> = rel
        .iter()
        .map(|s| s.to_string_lossy().trim_end_matches(".rs").to_string())
        .collect();
    if segs == ["lib"] || segs == ["main"] {
        return vec![];
    }
    if segs.last().is_some_and(|s| s == "mod") {
        segs.pop();
    }
    segs
}

fn identifier_paths(s: &str) -> Vec<Vec<String>> {
    // every `a::b::c` run of identifiers that is not itself preceded by `::`
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let ident = |j: usize| b[j].is_ascii_alphanumeric() || b[j] == b'_';
        if ident(i) && (i == 0 || !(ident(i - 1) || (i >= 2 && &b[i - 2..i] == b"::"))) {
            let mut segs = Vec::new();
            let mut j = i;
            loop {
                let st = j;
                while j < b.len() && ident(j) {
                    j += 1;
                }
                segs.push(s[st..j].to_string());
                if b[j..].starts_with(b"::") && j + 2 < b.len() && ident(j + 2) {
                    j += 2;
                } else {
                    break;
                }
            }
            if segs.len() > 1 {
                out.push(segs);
            }
            i = j.max(i + 1);
        } else {
            i += 1;
        }
    }
    out
}

/// The file-level import graph of one crate's `src/` (binaries under `src/bin/` are crates of
/// their own and left out).
fn import_graph(src: &Path) -> BTreeMap<Module, BTreeSet<Module>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    files.retain(|f| !f.strip_prefix(src).expect("under src").starts_with("bin"));
    let texts: BTreeMap<Module, String> = files
        .iter()
        .map(|f| {
            let text = std::fs::read_to_string(f).expect("readable source");
            (module_of(src, f), strip_test_modules(&strip(&text)))
        })
        .collect();
    let children = |m: &Module| -> BTreeSet<String> {
        texts
            .keys()
            .filter(|k| k.len() == m.len() + 1 && k[..m.len()] == m[..])
            .map(|k| k[m.len()].clone())
            .collect()
    };
    let absolute = |m: &Module, p: &[String]| -> Option<Vec<String>> {
        let first = p.first()?;
        Some(match first.as_str() {
            "crate" => p[1..].to_vec(),
            "self" => m.iter().cloned().chain(p[1..].iter().cloned()).collect(),
            "super" => {
                let mut base = m.clone();
                let mut q = p;
                while q.first().is_some_and(|x| x == "super") {
                    base.pop();
                    q = &q[1..];
                }
                base.into_iter().chain(q.iter().cloned()).collect()
            }
            c if children(m).contains(c) => m.iter().cloned().chain(p.iter().cloned()).collect(),
            _ => return None,
        })
    };
    let uses = |text: &str| -> Vec<(bool, Vec<String>)> {
        let mut out = Vec::new();
        let mut rest = text;
        while let Some(k) = rest.find("use ") {
            let before = rest[..k].trim_end();
            let public = before.ends_with("pub") || before.ends_with(')');
            let boundary = k == 0
                || !rest.as_bytes()[k - 1].is_ascii_alphanumeric()
                    && rest.as_bytes()[k - 1] != b'_';
            let end = rest[k..].find(';').map_or(rest.len(), |e| k + e);
            if boundary {
                for p in expand(&rest[k + 4..end]) {
                    out.push((public, p));
                }
            }
            rest = &rest[k + 4..];
        }
        out
    };
    // re-exports: module -> name -> absolute path of what it re-exports
    let mut reexports: BTreeMap<Module, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    for (m, text) in &texts {
        for (public, p) in uses(text) {
            if public && p.last().is_some_and(|x| x != "*") {
                if let Some(abs) = absolute(m, &p) {
                    reexports
                        .entry(m.clone())
                        .or_default()
                        .insert(p.last().cloned().unwrap_or_default(), abs);
                }
            }
        }
    }
    fn resolve(
        segs: &[String],
        texts: &BTreeMap<Module, String>,
        reexports: &BTreeMap<Module, BTreeMap<String, Vec<String>>>,
        depth: usize,
    ) -> Option<Module> {
        for k in (0..=segs.len()).rev() {
            let m: Module = segs[..k].to_vec();
            if texts.contains_key(&m) {
                if let Some(target) = segs.get(k).and_then(|n| reexports.get(&m)?.get(n)) {
                    if depth < 8 {
                        let mut next = target.clone();
                        next.extend(segs[k + 1..].iter().cloned());
                        if let Some(r) = resolve(&next, texts, reexports, depth + 1) {
                            if r != m {
                                return Some(r);
                            }
                        }
                    }
                }
                return Some(m);
            }
        }
        None
    }
    let mut graph: BTreeMap<Module, BTreeSet<Module>> = BTreeMap::new();
    for (m, text) in &texts {
        let mut paths: Vec<Vec<String>> = uses(text).into_iter().map(|(_, p)| p).collect();
        paths.extend(identifier_paths(text));
        let edges = graph.entry(m.clone()).or_default();
        for p in paths {
            if let Some(abs) = absolute(m, &p) {
                if let Some(t) = resolve(&abs, &texts, &reexports, 0) {
                    if &t != m {
                        edges.insert(t);
                    }
                }
            }
        }
    }
    graph
}

/// The strongly connected components with more than one file (Tarjan).
fn cycles(graph: &BTreeMap<Module, BTreeSet<Module>>) -> Vec<Vec<Module>> {
    struct T<'a> {
        g: &'a BTreeMap<Module, BTreeSet<Module>>,
        index: BTreeMap<&'a Module, usize>,
        low: BTreeMap<&'a Module, usize>,
        stack: Vec<&'a Module>,
        on: BTreeSet<&'a Module>,
        out: Vec<Vec<Module>>,
    }
    fn visit<'a>(t: &mut T<'a>, v: &'a Module) {
        let n = t.index.len();
        t.index.insert(v, n);
        t.low.insert(v, n);
        t.stack.push(v);
        t.on.insert(v);
        for w in t.g.get(v).into_iter().flatten() {
            let Some((w, _)) = t.g.get_key_value(w) else {
                continue;
            };
            if !t.index.contains_key(w) {
                visit(t, w);
                let lw = t.low[w];
                let lv = t.low.get_mut(v).expect("visited");
                *lv = (*lv).min(lw);
            } else if t.on.contains(w) {
                let iw = t.index[w];
                let lv = t.low.get_mut(v).expect("visited");
                *lv = (*lv).min(iw);
            }
        }
        if t.low[v] == t.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = t.stack.pop() {
                t.on.remove(w);
                comp.push(w.clone());
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                t.out.push(comp);
            }
        }
    }
    let mut t = T {
        g: graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in graph.keys() {
        if !t.index.contains_key(v) {
            visit(&mut t, v);
        }
    }
    t.out
}

fn name(m: &Module) -> String {
    if m.is_empty() {
        "lib".into()
    } else {
        m.join("::")
    }
}

#[test]
fn no_crate_has_an_import_cycle_between_its_files() {
    let mut found = Vec::new();
    let crates = repo_root().join("crates");
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&crates)
        .expect("crates/")
        .flatten()
        .map(|e| e.path().join("src"))
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    assert!(dirs.len() >= 8, "found the crates: {dirs:?}");
    for src in dirs {
        let g = import_graph(&src);
        for comp in cycles(&g) {
            found.push(format!(
                "{}: {}",
                src.parent().expect("crate dir").display(),
                comp.iter().map(name).collect::<Vec<_>>().join(" <-> ")
            ));
        }
    }
    assert!(
        found.is_empty(),
        "files that import each other:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_checker_finds_a_cycle_and_follows_re_exports() {
    let dir = tempfile::tempdir().expect("tempdir");
    let src = dir.path();
    let write = |p: &str, s: &str| std::fs::write(src.join(p), s).expect("write");
    write(
        "lib.rs",
        "pub mod a;\npub mod b;\npub mod c;\npub use c::Thing;\n",
    );
    write(
        "a.rs",
        "use crate::b::Beta;\n/// crate::c::Not in a comment\npub struct Alpha;\n",
    );
    write(
        "b.rs",
        "pub struct Beta;\nfn f() -> crate::a::Alpha { crate::a::Alpha }\n",
    );
    // c names lib's re-export of its own item: not an edge to lib
    write(
        "c.rs",
        "pub struct Thing;\nfn g(_: crate::Thing) {}\n#[cfg(test)]\nmod tests { use crate::a::Alpha; }\n",
    );
    let g = import_graph(src);
    let cyc = cycles(&g);
    let names: Vec<Vec<String>> = cyc
        .iter()
        .map(|c| {
            let mut v: Vec<String> = c.iter().map(name).collect();
            v.sort();
            v
        })
        .collect();
    assert_eq!(names, vec![vec!["a".to_string(), "b".to_string()]], "{g:?}");
    assert!(g[&vec!["c".to_string()]].is_empty(), "{g:?}");
}

#[test]
fn no_source_file_is_longer_than_a_thousand_lines() {
    let mut files = Vec::new();
    rust_files(&repo_root().join("crates"), &mut files);
    rust_files(&repo_root().join("tests"), &mut files);
    let long: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let n = std::fs::read_to_string(f).ok()?.lines().count();
            (n > 1000).then(|| format!("{} ({n} lines)", f.display()))
        })
        .collect();
    assert!(files.len() > 100);
    assert!(long.is_empty(), "split these files: {long:?}");
}

#[test]
fn docs_code_and_configs_do_not_speak_of_development_rounds() {
    let root = repo_root();
    let mut files = vec![root.join("README.md"), root.join("ARCHITECTURE.md")];
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| {
                [
                    "rs", "md", "toml", "sh", "py", "js", "html", "json", "yaml", "yml",
                ]
                .contains(&x.to_str().unwrap_or(""))
            }) {
                out.push(p);
            }
        }
    }
    for d in ["docs", "crates", "configs"] {
        walk(&root.join(d), &mut files);
    }
    // what `grep -rniE 'session [0-9]|issue [0-9]'` finds, without the test's own patterns
    let words = [["ses", "sion "].concat(), ["iss", "ue "].concat()];
    let mut hits = Vec::new();
    for f in &files {
        let Ok(text) = std::fs::read_to_string(f) else {
            continue;
        };
        for (n, line) in text.lines().enumerate() {
            let lower = line.to_lowercase();
            for w in &words {
                let mut from = 0;
                while let Some(k) = lower[from..].find(w.as_str()) {
                    let at = from + k + w.len();
                    if lower[at..].starts_with(|c: char| c.is_ascii_digit()) {
                        hits.push(format!("{}:{}: {line}", f.display(), n + 1));
                    }
                    from = at;
                }
            }
        }
    }
    assert!(files.len() > 100);
    assert!(hits.is_empty(), "{}", hits.join("\n"));
}
