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
