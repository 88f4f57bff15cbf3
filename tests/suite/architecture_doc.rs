//! `docs/architecture.md` tells the truth about the crates: its table has a row for every
//! workspace crate, each row names every direct dependency that crate's `Cargo.toml`
//! declares, and every workspace crate a row names is a real dependency.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

/// The workspace's packages from `cargo metadata`: name -> (normal, dev) dependency names.
fn packages() -> BTreeMap<String, (BTreeSet<String>, BTreeSet<String>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(env!("CARGO"))
        .args(["metadata", "--no-deps", "--format-version", "1", "--offline"])
        .current_dir(root)
        .output()
        .expect("cargo runs");
    assert!(out.status.success(), "cargo metadata failed: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let mut map = BTreeMap::new();
    for p in meta["packages"].as_array().expect("packages") {
        let (mut normal, mut dev) = (BTreeSet::new(), BTreeSet::new());
        for d in p["dependencies"].as_array().expect("dependencies") {
            let name = d["rename"].as_str().or(d["name"].as_str()).expect("a name").to_string();
            match d["kind"].as_str() {
                None => normal.insert(name),
                Some("dev") => dev.insert(name),
                Some(_) => false,
            };
        }
        map.insert(p["name"].as_str().expect("name").to_string(), (normal, dev));
    }
    map
}

/// The rows of the "Crates" table: crate name -> the words of its "depends on" column.
fn table() -> BTreeMap<String, BTreeSet<String>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/architecture.md");
    let text = std::fs::read_to_string(&path).expect("docs/architecture.md");
    let section = text.split("## Crates").nth(1).expect("a Crates section");
    let section = section.split("\n## ").next().unwrap_or(section);
    let mut rows = BTreeMap::new();
    for line in section.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.split(" | ").collect();
        assert!(cells.len() >= 3, "a table row has three columns: {line}");
        let name = cells[0].trim_start_matches("| `").split('`').next().expect("a crate name").to_string();
        let words = cells[cells.len() - 1]
            .split(|c: char| !(c.is_ascii_alphanumeric() || c == '-' || c == '_'))
            .filter(|w| !w.is_empty())
            .map(str::to_string)
            .collect();
        rows.insert(name, words);
    }
    rows
}

#[test]
fn the_crates_table_names_every_dependency_and_no_false_one() {
    let packages = packages();
    let rows = table();
    let members: BTreeSet<&String> = packages.keys().collect();
    for (name, (normal, dev)) in &packages {
        let words = rows.get(name).unwrap_or_else(|| panic!("docs/architecture.md has no row for `{name}`"));
        // The root owns the examples, benches and tests: its dev-dependencies are part of
        // what it is built with; the others' dev-dependencies are test plumbing.
        let declared: BTreeSet<&String> =
            if name == "endoscopic-oct" { normal.iter().chain(dev).collect() } else { normal.iter().collect() };
        let missing: Vec<&&String> = declared.iter().filter(|d| !words.contains(d.as_str())).collect();
        assert!(missing.is_empty(), "the row of `{name}` does not name its dependencies {missing:?}");
        let claimed: Vec<&String> =
            words.iter().filter(|w| members.contains(w) && *w != name && !declared.contains(w)).collect();
        assert!(claimed.is_empty(), "the row of `{name}` names {claimed:?}, which it does not depend on");
    }
    let extra: Vec<&String> = rows.keys().filter(|r| !packages.contains_key(*r)).collect();
    assert!(extra.is_empty(), "rows for crates that are not in the workspace: {extra:?}");
}

/// The top-level modules of one crate's `src/` and the sibling modules each one names
/// through a `crate::` path (in `use` lines, grouped `use crate::{...}` lists or inline
/// paths; comments, and so doc links, do not count).
fn module_imports(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    fn walk(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        for e in std::fs::read_dir(dir).expect("src is readable").flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(src, &mut files);
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(src).expect("under src");
        let top = rel.iter().next().expect("a file").to_string_lossy().trim_end_matches(".rs").to_string();
        if top == "lib" || top == "main" || top == "bin" {
            continue;
        }
        let text: String = std::fs::read_to_string(&f)
            .expect("readable source")
            .lines()
            .map(|l| l.split("//").next().unwrap_or(""))
            .collect::<Vec<_>>()
            .join("\n");
        let deps = graph.entry(top.clone()).or_default();
        let ident = |s: &str| s.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect::<String>();
        for (i, _) in text.match_indices("crate::") {
            let rest = &text[i + "crate::".len()..];
            if let Some(group) = rest.strip_prefix('{') {
                let body = &group[..group.find('}').unwrap_or(group.len())];
                deps.extend(body.split(',').map(|p| ident(p.trim())).filter(|w| !w.is_empty()));
            } else {
                deps.insert(ident(rest));
            }
        }
        deps.remove(&top);
    }
    let names: BTreeSet<String> = graph.keys().cloned().collect();
    graph.values_mut().for_each(|d| d.retain(|m| names.contains(m)));
    graph
}

/// A cycle through `graph`, if there is one.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(n.to_string(), 1);
        path.push(n.to_string());
        for d in graph.get(n).into_iter().flatten() {
            match state.get(d.as_str()).copied().unwrap_or(0) {
                1 => {
                    let start = path.iter().position(|p| p == d).expect("on the path");
                    let mut c = path[start..].to_vec();
                    c.push(d.clone());
                    return Some(c);
                }
                0 => {
                    if let Some(c) = visit(d, graph, state, path) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        path.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    graph.keys().find_map(|n| {
        if state.get(n.as_str()).copied().unwrap_or(0) == 0 {
            visit(n, graph, &mut state, &mut Vec::new())
        } else {
            None
        }
    })
}

/// No crate's modules import each other in a circle (the layering docs/architecture.md
/// draws): a shared type lives in its own module instead.
#[test]
fn no_module_of_a_crate_imports_another_in_a_circle() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut checked = 0;
    for crate_dir in std::fs::read_dir(root).expect("the workspace").flatten().map(|e| e.path()) {
        let src = crate_dir.join("src");
        if !crate_dir.join("Cargo.toml").exists() || !src.is_dir() {
            continue;
        }
        let graph = module_imports(&src);
        assert!(graph.len() < 200, "{}: {} modules", crate_dir.display(), graph.len());
        if let Some(c) = find_cycle(&graph) {
            panic!("{}: modules import each other in a circle: {}", crate_dir.display(), c.join(" -> "));
        }
        checked += 1;
    }
    assert!(checked >= 8, "only {checked} crates found");
    // The checker finds a circle where there is one.
    let mut g = BTreeMap::new();
    g.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    g.insert("b".to_string(), BTreeSet::from(["c".to_string()]));
    g.insert("c".to_string(), BTreeSet::from(["a".to_string()]));
    assert_eq!(find_cycle(&g).map(|c| c.len()), Some(4));
    g.get_mut("c").expect("c").clear();
    assert_eq!(find_cycle(&g), None);
}
