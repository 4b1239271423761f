//! The layer rules of ARCHITECTURE.md, checked on the source: every `crate::` path in a module
//! points to a layer that module may import, and the module import graph has no circles.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Layers a module's own code may import, by the module's first path segment (or
/// `service::jobs` / `service::http`). Test code may import `data` as well (fixtures).
fn allowed(layer: &str) -> &'static [&'static str] {
    match layer {
        "core" => &["core"],
        "local" => &["core", "local"],
        "io" => &["core", "io"],
        "features" => &["core", "local", "io", "features"],
        "data" => &["core", "local", "io", "data"],
        "pipeline" => &["core", "local", "io", "features", "pipeline"],
        "render" => &["core", "render"],
        "service::jobs" => &["core", "io", "features", "pipeline", "service::jobs"],
        "service::http" => &[
            "core",
            "io",
            "features",
            "pipeline",
            "render",
            "service::jobs",
            "service::http",
        ],
        "service" => &[
            "core",
            "io",
            "features",
            "pipeline",
            "service",
            "service::jobs",
            "service::http",
        ],
        "cli" => &[
            "core", "local", "io", "features", "data", "pipeline", "render", "service", "cli",
        ],
        "lib" => &[],
        other => panic!("module layer `{other}` is not in ARCHITECTURE.md; add it there and here"),
    }
}

fn layer_of(module: &str) -> String {
    let mut parts = module.split("::");
    match parts.next() {
        Some("service") => match parts.next() {
            Some(sub @ ("jobs" | "http")) => format!("service::{sub}"),
            _ => "service".into(),
        },
        Some(first) => first.into(),
        None => "lib".into(),
    }
}

struct Source {
    module: String,
    main: String,
    test: String,
}

fn rs_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rs_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn sources() -> Vec<Source> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rs_files(&src, &mut files);
    files.sort();
    files
        .into_iter()
        .filter(|p| !p.ends_with("main.rs"))
        .map(|p| {
            let rel = p.strip_prefix(&src).unwrap().with_extension("");
            let mut parts: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            if parts.last().is_some_and(|l| l == "mod" || l == "lib") {
                parts.pop();
            }
            let text = std::fs::read_to_string(&p).unwrap();
            let (main, test) = match text.find("#[cfg(test)]") {
                Some(i) => (text[..i].to_string(), text[i..].to_string()),
                None => (text, String::new()),
            };
            Source {
                module: parts.join("::"),
                main,
                test,
            }
        })
        .collect()
}

/// The modules named by every `crate::a::b…` and `super::…` path in `text`, resolved to the
/// longest known module prefix.
/// `in_tests`: `text` sits in the file's `mod tests`, one level below the file's module.
fn imports(text: &str, me: &str, in_tests: bool, known: &BTreeSet<String>) -> Vec<String> {
    let mut out = Vec::new();
    let bytes = text.as_bytes();
    for (start, anchor) in [("crate::", true), ("super::", false)] {
        let mut from = 0;
        while let Some(i) = text[from..].find(start) {
            let at = from + i;
            from = at + start.len();
            if at > 0 && (bytes[at - 1].is_ascii_alphanumeric() || bytes[at - 1] == b'_') {
                continue;
            }
            let mut path: Vec<String> = if anchor {
                Vec::new()
            } else {
                let mut base: Vec<String> = me.split("::").map(String::from).collect();
                if !in_tests {
                    base.pop();
                }
                base
            };
            let rest = &text[from..];
            let mut group: Option<&str> = None;
            let mut r = rest;
            loop {
                if let Some(g) = r.strip_prefix('{') {
                    group = g.split('}').next();
                    break;
                }
                let ident: String = r
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if ident.is_empty() || ident.starts_with(|c: char| c.is_ascii_uppercase()) {
                    break;
                }
                r = &r[ident.len()..];
                path.push(ident);
                match r.strip_prefix("::") {
                    Some(next) => r = next,
                    None => break,
                }
            }
            // `use crate::a::{b, c::D}` names a::b and a::c.
            let mut paths = vec![path.clone()];
            if let Some(g) = group {
                paths = g
                    .split(',')
                    .map(|item| {
                        let head: String = item
                            .trim()
                            .chars()
                            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                            .collect();
                        let mut p = path.clone();
                        if !head.is_empty() && head != "self" {
                            p.push(head);
                        }
                        p
                    })
                    .collect();
            }
            for mut path in paths {
                while !path.is_empty() && !known.contains(&path.join("::")) {
                    path.pop();
                }
                if !path.is_empty() {
                    out.push(path.join("::"));
                }
            }
        }
    }
    out
}

#[test]
fn imports_point_down_the_layers_of_architecture_md() {
    let srcs = sources();
    let known: BTreeSet<String> = srcs.iter().map(|s| s.module.clone()).collect();
    let mut bad = Vec::new();
    for s in &srcs {
        let layer = layer_of(&s.module);
        for (code, in_tests) in [(&s.main, false), (&s.test, true)] {
            for target in imports(code, &s.module, in_tests, &known) {
                let tl = layer_of(&target);
                let ok = allowed(&layer).contains(&tl.as_str()) || (in_tests && tl == "data");
                if !ok && !s.module.is_empty() {
                    bad.push(format!("{} ({layer}) imports {target} ({tl})", s.module));
                }
            }
        }
    }
    assert!(
        bad.is_empty(),
        "imports against the layers:\n{}",
        bad.join("\n")
    );
}

#[test]
fn the_module_import_graph_has_no_circles() {
    let srcs = sources();
    let known: BTreeSet<String> = srcs.iter().map(|s| s.module.clone()).collect();
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for s in &srcs {
        let deps = imports(&s.main, &s.module, false, &known)
            .into_iter()
            // A folder's mod.rs declares its children; that is not an import.
            .filter(|t| {
                t != &s.module && !t.starts_with(&format!("{}::", s.module)) && !s.module.is_empty()
            })
            .collect();
        graph.insert(s.module.clone(), deps);
    }
    // Depth-first search with colours; report the first cycle found.
    fn visit(
        n: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match state.get(n) {
            Some(2) => return None,
            Some(1) => {
                let i = stack.iter().position(|s| s == n).unwrap_or(0);
                let mut c = stack[i..].to_vec();
                c.push(n.to_string());
                return Some(c);
            }
            _ => {}
        }
        state.insert(n.to_string(), 1);
        stack.push(n.to_string());
        for d in g.get(n).into_iter().flatten() {
            if let Some(c) = visit(d, g, state, stack) {
                return Some(c);
            }
        }
        stack.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in graph.keys() {
        if let Some(c) = visit(n, &graph, &mut state, &mut Vec::new()) {
            panic!("import circle: {}", c.join(" -> "));
        }
    }
}

#[test]
fn the_layer_check_catches_an_upward_import() {
    let known: BTreeSet<String> = ["core::cloud", "features::smooth", "features"]
        .into_iter()
        .map(String::from)
        .collect();
    let found = imports(
        "use crate::features::smooth::Params;\nfn f() { super::x() }",
        "core::cloud",
        false,
        &known,
    );
    assert_eq!(found, vec!["features::smooth".to_string()]);
    assert!(!allowed(&layer_of("core::cloud")).contains(&layer_of(&found[0]).as_str()));
    let grouped = imports(
        "use crate::features::{smooth::Params, self};",
        "core::cloud",
        false,
        &known,
    );
    assert_eq!(grouped, vec!["features::smooth", "features"]);
}

#[test]
fn only_the_job_lifecycle_writes_job_records_job_metrics_and_events() {
    let writes = [
        ".hub.publish(",
        ".store.insert(",
        ".store.claim_next(",
        ".store.set_progress(",
        ".store.finish(",
        ".store.delete(",
        ".hub.inject(",
        ".store.requeue_at_start(",
        ".store.requeue_expired(",
        ".store.release(",
        ".store.heartbeat(",
        ".store.request_cancel(",
        ".store.append_event(",
        "metrics.jobs_",
        "metrics.queue_depth",
        "metrics.workers_busy",
        "metrics.stage_duration",
        "metrics.job_duration",
        "metrics.points_processed",
    ];
    let mut bad = Vec::new();
    for s in sources() {
        if !s.module.starts_with("service") || s.module == "service::jobs::lifecycle" {
            continue;
        }
        for w in writes {
            if s.main.contains(w) {
                bad.push(format!("{} calls {w}", s.module));
            }
        }
    }
    assert!(
        bad.is_empty(),
        "job writes outside service::jobs::lifecycle:\n{}",
        bad.join("\n")
    );
}
