//! The crate's top-level modules import one way (src/lib.rs draws the layers): every `crate::NAME`
//! path in a module's files is an edge to module NAME, and the graph of those edges has no cycle.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// module -> (module it names -> the files that name it), read from every .rs file under `src`.
fn imports(src: &Path) -> BTreeMap<String, BTreeMap<String, BTreeSet<String>>> {
    let mut graph: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for path in common::walk(src).into_iter().filter(|p| p.ends_with(".rs")) {
        let rel = Path::new(&path).strip_prefix(src).unwrap().to_string_lossy().to_string();
        let module = rel.split('/').next().unwrap().trim_end_matches(".rs").to_string();
        let text = std::fs::read_to_string(&path).unwrap();
        for (at, _) in text.match_indices("crate::") {
            let name: String = text[at + 7..].chars().take_while(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '_').collect();
            if !name.is_empty() && name != module {
                graph.entry(module.clone()).or_default().entry(name).or_default().insert(rel.clone());
            }
        }
    }
    graph
}

/// A cycle of the graph, as the modules along it, if there is one.
fn cycle(graph: &BTreeMap<String, BTreeMap<String, BTreeSet<String>>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        graph: &BTreeMap<String, BTreeMap<String, BTreeSet<String>>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|p| p == n) {
            let mut c = path[i..].to_vec();
            c.push(n.to_string());
            return Some(c);
        }
        if !done.insert(n.to_string()) {
            return None;
        }
        path.push(n.to_string());
        for next in graph.get(n).into_iter().flat_map(|e| e.keys()) {
            if let Some(c) = visit(next, graph, path, done) {
                return Some(c);
            }
        }
        path.pop();
        None
    }
    let mut done = BTreeSet::new();
    graph.keys().find_map(|n| visit(n, graph, &mut Vec::new(), &mut done))
}

#[test]
fn no_import_cycle_runs_between_top_level_modules() {
    let graph = imports(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(graph.contains_key("cli") && graph["cli"].contains_key("config"), "the reader finds the crate's imports: {graph:?}");
    if let Some(c) = cycle(&graph) {
        let edges: Vec<String> = c.windows(2).map(|w| format!("{} -> {} ({:?})", w[0], w[1], graph[&w[0]][&w[1]])).collect();
        panic!("an import cycle: {}", edges.join(", "));
    }
}

#[test]
fn the_cycle_finder_finds_a_cycle() {
    let edge = |a: &str, b: &str| (a.to_string(), BTreeMap::from([(b.to_string(), BTreeSet::from(["f.rs".to_string()]))]));
    let graph = BTreeMap::from([edge("a", "b"), edge("b", "c"), edge("c", "a")]);
    assert_eq!(cycle(&graph), Some(vec!["a".into(), "b".into(), "c".into(), "a".into()]));
    let line = BTreeMap::from([edge("a", "b"), edge("b", "c")]);
    assert_eq!(cycle(&line), None);
}
