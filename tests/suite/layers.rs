//! The layer rules of docs/ARCHITECTURE.md, enforced on the parsed source (`syn`): every
//! path a library module names into the library — in a `use` tree at any depth, in code,
//! in a macro's tokens, through `crate::`, `super::` or `self::` — must lead to its own
//! layer or one its row of the table allows (so there is no import circle between
//! layers); the agent core names no I/O, clock, thread, process environment, hash-ordered
//! container, RNG, or a crate that would bring one (rayon, reqwest, ort, nalgebra, faer).
//! Items under `#[cfg(test)]` (and files that open with `#![cfg(test)]`) may use any
//! layer, as integration tests do. All of `src/` is read — the binary's `main.rs` and
//! `cli/` (above every layer: they may name any, and only through `histnav::`) — and
//! `benches/` (likewise).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use syn::visit::Visit;

/// The allowed imports, bottom-up: each layer may name the layers listed (and itself).
/// Keep in step with the table in docs/ARCHITECTURE.md (a test below compares them).
const LAYERS: &[(&str, &[&str])] = &[
    ("math", &[]),
    ("task", &["math"]),
    ("oracle", &["math", "task"]),
    ("core", &["math", "task", "oracle"]),
    ("sim", &["math", "task", "oracle"]),
    ("eval", &["math", "task", "oracle", "core", "sim"]),
    ("trace", &["math", "task", "oracle", "core"]),
    ("protocol", &["math", "task", "oracle"]),
    ("run", &["math", "task", "oracle", "core", "sim", "eval", "trace", "protocol"]),
    ("viz", &["math", "task", "oracle", "core", "sim", "eval", "trace", "run"]),
    ("request", &["math", "task", "oracle", "core", "sim", "eval", "trace", "protocol", "run", "viz"]),
];

/// What the pure core may not name: I/O, clocks, threads, the process environment,
/// processes (std modules); hash-ordered containers (types, wherever they come from);
/// randomness and crates that do I/O, threads or CPU-dependent float kernels.
const CORE_FORBIDDEN_STD: &[&str] = &["fs", "io", "net", "time", "thread", "env", "process"];
const CORE_FORBIDDEN_TYPES: &[&str] = &["HashMap", "HashSet", "Instant", "SystemTime"];
const CORE_FORBIDDEN_CRATES: &[&str] =
    &["rand", "rand_chacha", "getrandom", "rayon", "reqwest", "ort", "nalgebra", "faer", "memmap2", "libc", "tokio"];

/// Which crate a file belongs to.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Krate {
    /// The library (`src/` but `main.rs` and `cli/`).
    Lib,
    /// The binary (`src/main.rs`, `src/cli/`): above every layer, reaches them as `histnav::`.
    Bin,
    /// A bench (`benches/*.rs`): likewise.
    Bench,
}

/// A file's crate and module path (`src/run/replay/env.rs` is the library's `run::replay::env`).
fn module_of(rel: &Path) -> (Krate, Vec<String>) {
    let parts: Vec<String> = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
    let (krate, mut path) = match parts.first().map(String::as_str) {
        Some("benches") => return (Krate::Bench, Vec::new()),
        Some("src") => {
            let rest = parts[1..].to_vec();
            let bin = rest.first().is_some_and(|p| p == "main.rs" || p == "cli");
            (if bin { Krate::Bin } else { Krate::Lib }, rest)
        }
        _ => panic!("not a source path: {}", rel.display()),
    };
    let last = path.pop().unwrap_or_default();
    let stem = last.trim_end_matches(".rs");
    if !matches!(stem, "mod" | "lib" | "main") {
        path.push(stem.to_string());
    }
    (krate, path)
}

/// One thing a file names, resolved: the crate it is in and its absolute path there
/// (`Lib` paths start with a layer), or an outside crate's path (`None`).
#[derive(Clone, Debug)]
struct Named {
    krate: Option<Krate>,
    path: Vec<String>,
    line: usize,
    /// Named by a `pub use`: a re-export, which the file-level graph follows through.
    reexport: bool,
}

/// Walks one file: every `use` tree, every path in code, every macro's tokens; skips
/// `#[cfg(test)]` items; keeps the module stack for `super::` and `self::`.
struct Walker {
    krate: Krate,
    module: Vec<String>,
    /// Child modules declared at each level of `module` (a `use` may start with one).
    children: Vec<BTreeSet<String>>,
    found: Vec<Named>,
    /// Inside a `pub use` item.
    in_pub_use: bool,
}

fn is_cfg_test(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("cfg") && a.parse_args::<syn::Meta>().is_ok_and(|m| matches!(&m, syn::Meta::Path(p) if p.is_ident("test")))
    })
}

fn item_attrs(item: &syn::Item) -> &[syn::Attribute] {
    use syn::Item::*;
    match item {
        Const(i) => &i.attrs,
        Enum(i) => &i.attrs,
        ExternCrate(i) => &i.attrs,
        Fn(i) => &i.attrs,
        ForeignMod(i) => &i.attrs,
        Impl(i) => &i.attrs,
        Macro(i) => &i.attrs,
        Mod(i) => &i.attrs,
        Static(i) => &i.attrs,
        Struct(i) => &i.attrs,
        Trait(i) => &i.attrs,
        TraitAlias(i) => &i.attrs,
        Type(i) => &i.attrs,
        Union(i) => &i.attrs,
        Use(i) => &i.attrs,
        _ => &[],
    }
}

impl Walker {
    /// `segments` as written, resolved against the module stack.
    fn resolve(&self, segments: &[String], line: usize) -> Named {
        let reexport = self.in_pub_use;
        match segments.first().map(String::as_str) {
            Some("crate") => Named { krate: Some(self.krate), path: segments[1..].to_vec(), line, reexport },
            Some("super") | Some("self") => {
                let mut base = self.module.clone();
                let mut rest = segments;
                while let Some(first) = rest.first() {
                    match first.as_str() {
                        "super" => {
                            base.pop();
                        }
                        "self" => {}
                        _ => break,
                    }
                    rest = &rest[1..];
                }
                base.extend(rest.iter().cloned());
                Named { krate: Some(self.krate), path: base, line, reexport }
            }
            Some("histnav") if self.krate != Krate::Lib => Named { krate: Some(Krate::Lib), path: segments[1..].to_vec(), line, reexport },
            Some(first) if self.children.last().is_some_and(|c| c.contains(first)) => {
                // A child module of this one (2018 uniform paths).
                let mut base = self.module.clone();
                base.extend(segments.iter().cloned());
                Named { krate: Some(self.krate), path: base, line, reexport }
            }
            _ => Named { krate: None, path: segments.to_vec(), line, reexport },
        }
    }

    /// A path in code or macro tokens. One name alone there is a local, a function or a
    /// type in scope, never a module (a module is no value and no type): `let goal = …`
    /// names no child module `goal`.
    fn note_code(&mut self, segments: Vec<String>, line: usize) {
        let lone_child = segments.len() == 1 && self.children.last().is_some_and(|c| c.contains(&segments[0]));
        if !lone_child {
            self.note(segments, line);
        }
    }

    fn note(&mut self, segments: Vec<String>, line: usize) {
        if !segments.is_empty() {
            let n = self.resolve(&segments, line);
            self.found.push(n);
        }
    }

    /// Every path of a `use` tree, in full (`use a::{b, c::{d, e}}` is a::b, a::c::d, a::c::e).
    fn use_tree(&mut self, prefix: &mut Vec<String>, tree: &syn::UseTree, line: usize) {
        match tree {
            syn::UseTree::Path(p) => {
                prefix.push(p.ident.to_string());
                self.use_tree(prefix, &p.tree, line);
                prefix.pop();
            }
            syn::UseTree::Name(n) => {
                let mut full = prefix.clone();
                if n.ident != "self" {
                    full.push(n.ident.to_string());
                }
                self.note(full, line);
            }
            syn::UseTree::Rename(r) => {
                let mut full = prefix.clone();
                if r.ident != "self" {
                    full.push(r.ident.to_string());
                }
                self.note(full, line);
            }
            syn::UseTree::Glob(_) => self.note(prefix.clone(), line),
            syn::UseTree::Group(g) => {
                for t in &g.items {
                    self.use_tree(prefix, t, line);
                }
            }
        }
    }

    /// Paths inside a macro's tokens (`format!("{}", crate::run::x())`, `vec![HashMap::new()]`):
    /// runs of `ident :: ident …`, and lone forbidden type names.
    fn tokens(&mut self, ts: proc_macro2::TokenStream) {
        let mut run: Vec<String> = Vec::new();
        let mut line = 0;
        let mut colons = 0;
        for tt in ts {
            match tt {
                proc_macro2::TokenTree::Ident(i) => {
                    if run.is_empty() || colons == 2 {
                        if run.is_empty() {
                            line = i.span().start().line;
                        }
                        run.push(i.to_string());
                    } else {
                        let done = std::mem::take(&mut run);
                        self.note_code(done, line);
                        line = i.span().start().line;
                        run.push(i.to_string());
                    }
                    colons = 0;
                }
                proc_macro2::TokenTree::Punct(p) if p.as_char() == ':' && !run.is_empty() => colons += 1,
                proc_macro2::TokenTree::Group(g) => {
                    let done = std::mem::take(&mut run);
                    self.note_code(done, line);
                    colons = 0;
                    self.tokens(g.stream());
                }
                _ => {
                    let done = std::mem::take(&mut run);
                    self.note_code(done, line);
                    colons = 0;
                }
            }
        }
        self.note_code(run, line);
    }
}

impl<'ast> Visit<'ast> for Walker {
    fn visit_file(&mut self, f: &'ast syn::File) {
        let mods = f.items.iter().filter_map(|i| if let syn::Item::Mod(m) = i { Some(m.ident.to_string()) } else { None });
        self.children.push(mods.collect());
        for item in &f.items {
            self.visit_item(item);
        }
        self.children.pop();
    }
    fn visit_item(&mut self, item: &'ast syn::Item) {
        if is_cfg_test(item_attrs(item)) {
            return;
        }
        syn::visit::visit_item(self, item);
    }
    fn visit_item_mod(&mut self, m: &'ast syn::ItemMod) {
        if let Some((_, items)) = &m.content {
            self.module.push(m.ident.to_string());
            let mods = items.iter().filter_map(|i| if let syn::Item::Mod(m) = i { Some(m.ident.to_string()) } else { None });
            self.children.push(mods.collect());
            for item in items {
                self.visit_item(item);
            }
            self.children.pop();
            self.module.pop();
        }
    }
    fn visit_item_use(&mut self, u: &'ast syn::ItemUse) {
        let line = u.use_token.span.start().line;
        self.in_pub_use = !matches!(u.vis, syn::Visibility::Inherited);
        self.use_tree(&mut Vec::new(), &u.tree, line);
        self.in_pub_use = false;
    }
    fn visit_path(&mut self, p: &'ast syn::Path) {
        let segments: Vec<String> = p.segments.iter().map(|s| s.ident.to_string()).collect();
        let line = p.segments.first().map_or(0, |s| s.ident.span().start().line);
        self.note_code(segments, line);
        syn::visit::visit_path(self, p);
    }
    // `pub(super)`, `pub(in crate::x)`: who may see an item, not a path it uses.
    fn visit_visibility(&mut self, _: &'ast syn::Visibility) {}
    fn visit_macro(&mut self, m: &'ast syn::Macro) {
        self.tokens(m.tokens.clone());
        syn::visit::visit_macro(self, m);
    }
    // Statements and impl items carry attributes too: `#[cfg(test)]` on them is test code.
    fn visit_stmt(&mut self, s: &'ast syn::Stmt) {
        if let syn::Stmt::Local(l) = s {
            if is_cfg_test(&l.attrs) {
                return;
            }
        }
        syn::visit::visit_stmt(self, s);
    }
    fn visit_impl_item_fn(&mut self, f: &'ast syn::ImplItemFn) {
        if !is_cfg_test(&f.attrs) {
            syn::visit::visit_impl_item_fn(self, f);
        }
    }
}

/// What `src/lib.rs` re-exports at the crate root (`pub use crate::task::Action` makes
/// `histnav::Action` a path into `task`): name → its path. Read once.
fn root_reexports() -> &'static BTreeMap<String, Vec<String>> {
    static ONCE: std::sync::OnceLock<BTreeMap<String, Vec<String>>> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        let text = std::fs::read_to_string(repo().join("src/lib.rs")).unwrap();
        let mut w = Walker { krate: Krate::Lib, module: Vec::new(), children: Vec::new(), found: Vec::new(), in_pub_use: false };
        for item in syn::parse_file(&text).unwrap().items {
            if let syn::Item::Use(u) = item {
                w.use_tree(&mut Vec::new(), &u.tree, 0);
            }
        }
        w.found.into_iter().filter_map(|n| Some((n.path.last()?.clone(), n.path))).collect()
    })
}

/// A walked file: its crate, its module path and what it names.
type Walked = (Krate, Vec<String>, Vec<Named>);

/// A file parsed and walked (`None` for a file that is test code as a whole).
fn walk(rel: &Path, text: &str) -> Result<Option<Walked>, syn::Error> {
    let file = syn::parse_file(text)?;
    if is_cfg_test(&file.attrs) {
        return Ok(None);
    }
    let (krate, module) = module_of(rel);
    let mut w = Walker { krate, module: module.clone(), children: Vec::new(), found: Vec::new(), in_pub_use: false };
    w.visit_file(&file);
    Ok(Some((krate, module, w.found)))
}

/// Every rule a file breaks, as `file:line: message`.
fn check_source(rel: &Path, text: &str) -> Vec<String> {
    let shown = rel.display().to_string();
    let (krate, module, mut found) = match walk(rel, text) {
        Ok(Some(w)) => w,
        Ok(None) => return Vec::new(),
        Err(e) => return vec![format!("{shown}:{}: does not parse: {e}", e.span().start().line)],
    };
    let allowed: BTreeMap<&str, &[&str]> = LAYERS.iter().copied().collect();
    let layer = module.first().cloned().unwrap_or_default();
    let reexported = root_reexports();
    let mut out = BTreeSet::new();
    for n in &mut found {
        // A root re-export stands for what it re-exports.
        let first = n.path.first().filter(|f| n.krate == Some(Krate::Lib) && !allowed.contains_key(f.as_str()));
        if let Some(p) = first.and_then(|f| reexported.get(f)) {
            n.path = p.iter().cloned().chain(n.path[1..].iter().cloned()).collect();
        }
    }
    for n in &found {
        let Some(first) = n.path.first() else { continue };
        match (krate, n.krate) {
            // The library naming itself: the table decides.
            // lib.rs declares the layers: it may name each, and only those.
            (Krate::Lib, Some(Krate::Lib)) if module.is_empty() && !allowed.contains_key(first.as_str()) => {
                out.insert(format!("{shown}:{}: names crate::{first}, which is no layer of the table", n.line));
            }
            (Krate::Lib, Some(Krate::Lib)) if module.is_empty() => {}
            (Krate::Lib, Some(Krate::Lib)) => {
                if *first == layer {
                    continue;
                }
                match allowed.get(first.as_str()) {
                    None => out.insert(format!("{shown}:{}: names crate::{first}, which is no layer of the table", n.line)),
                    Some(_) if !allowed[layer.as_str()].contains(&first.as_str()) => out.insert(format!(
                        "{shown}:{}: layer `{layer}` names `{}`, in layer `{first}`, which the table does not allow",
                        n.line,
                        n.path.join("::")
                    )),
                    Some(_) => false,
                };
            }
            // The binary and the benches reach the library as `histnav::`: any layer, but a layer.
            (Krate::Bin | Krate::Bench, Some(Krate::Lib)) if !allowed.contains_key(first.as_str()) => {
                out.insert(format!("{shown}:{}: names histnav::{first}, which is no layer of the table", n.line));
            }
            _ => {}
        }
        if krate == Krate::Lib && layer == "core" {
            let p: Vec<&str> = n.path.iter().map(String::as_str).collect();
            let std_module = n.krate.is_none() && matches!(p.first(), Some(&"std") | Some(&"core") | Some(&"alloc"));
            if std_module && p.get(1).is_some_and(|m| CORE_FORBIDDEN_STD.contains(m)) {
                out.insert(format!("{shown}:{}: the pure core names `{}::{}`", n.line, p[0], p[1]));
            }
            if let Some(t) = p.iter().find(|s| CORE_FORBIDDEN_TYPES.contains(s)) {
                out.insert(format!("{shown}:{}: the pure core names `{t}`", n.line));
            }
            if n.krate.is_none() && p.first().is_some_and(|c| CORE_FORBIDDEN_CRATES.contains(c)) {
                out.insert(format!("{shown}:{}: the pure core names the crate `{}`", n.line, p[0]));
            }
        }
    }
    out.into_iter().collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn every_path_in_src_and_benches_is_one_the_layer_table_allows() {
    let mut files = Vec::new();
    rust_files(&repo().join("src"), &mut files);
    rust_files(&repo().join("benches"), &mut files);
    let rel: Vec<PathBuf> = files.iter().map(|f| f.strip_prefix(repo()).unwrap().to_path_buf()).collect();
    // Everything is read: each layer, the binary, the benches.
    for (layer, _) in LAYERS {
        assert!(rel.iter().any(|r| module_of(r) == (Krate::Lib, vec![layer.to_string()]) || r.starts_with(format!("src/{layer}"))));
    }
    assert!(rel.iter().any(|r| r.starts_with("src/cli")) && rel.iter().any(|r| r.starts_with("benches")));
    let v: Vec<String> = rel.iter().flat_map(|r| check_source(r, &std::fs::read_to_string(repo().join(r)).unwrap())).collect();
    assert!(v.is_empty(), "layer rules broken ({}):\n{}", v.len(), v.join("\n"));
}

/// The library's files as a graph: an edge from a file to each file whose items it names
/// (through re-exports to where an item is defined; a `pub use` itself is no edge).
fn file_graph() -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let mut files = Vec::new();
    rust_files(&repo().join("src"), &mut files);
    let mut found: BTreeMap<Vec<String>, Vec<Named>> = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(repo()).unwrap().to_path_buf();
        let Some((krate, module, named)) = walk(&rel, &std::fs::read_to_string(&f).unwrap()).unwrap() else { continue };
        if krate != Krate::Lib || module.is_empty() {
            continue;
        }
        found.insert(module, named.into_iter().filter(|n| n.krate == Some(Krate::Lib)).collect());
    }
    let modules: Vec<Vec<String>> = found.keys().cloned().collect();
    let file_of = |p: &[String]| modules.iter().filter(|m| p.starts_with(m)).max_by_key(|m| m.len()).cloned();
    // (file, name) → the path a re-export stands for.
    let mut reexports: BTreeMap<(Vec<String>, String), Vec<String>> = BTreeMap::new();
    for (m, ns) in &found {
        for n in ns.iter().filter(|n| n.reexport) {
            if let Some(last) = n.path.last() {
                reexports.insert((m.clone(), last.clone()), n.path.clone());
            }
        }
    }
    let mut graph: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = BTreeMap::new();
    for (m, ns) in &found {
        let edges = graph.entry(m.clone()).or_default();
        for n in ns.iter().filter(|n| !n.reexport) {
            let mut p = n.path.clone();
            for _ in 0..4 {
                let Some(f) = file_of(&p) else { break };
                match p.get(f.len()).and_then(|name| reexports.get(&(f.clone(), name.clone()))) {
                    Some(to) if *to != p => p = to.iter().cloned().chain(p[f.len() + 1..].iter().cloned()).collect(),
                    _ => break,
                }
            }
            if let Some(f) = file_of(&p) {
                if f != *m {
                    edges.insert(f);
                }
            }
        }
    }
    graph
}

/// The strongly connected groups of more than one file (Tarjan's algorithm).
fn circles(graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Vec<Vec<String>> {
    struct T<'g> {
        g: &'g BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        index: BTreeMap<&'g Vec<String>, usize>,
        low: BTreeMap<&'g Vec<String>, usize>,
        stack: Vec<&'g Vec<String>>,
        on: BTreeSet<&'g Vec<String>>,
        out: Vec<Vec<String>>,
    }
    fn visit<'g>(t: &mut T<'g>, v: &'g Vec<String>) {
        let i = t.index.len();
        t.index.insert(v, i);
        t.low.insert(v, i);
        t.stack.push(v);
        t.on.insert(v);
        for w in t.g.get(v).into_iter().flatten() {
            let Some((w, _)) = t.g.get_key_value(w) else { continue };
            if !t.index.contains_key(w) {
                visit(t, w);
                let l = t.low[w].min(t.low[v]);
                t.low.insert(v, l);
            } else if t.on.contains(w) {
                let l = t.index[w].min(t.low[v]);
                t.low.insert(v, l);
            }
        }
        if t.low[v] == t.index[v] {
            let mut group = Vec::new();
            while let Some(w) = t.stack.pop() {
                t.on.remove(w);
                group.push(w.join("::"));
                if w == v {
                    break;
                }
            }
            if group.len() > 1 {
                group.sort();
                t.out.push(group);
            }
        }
    }
    let mut t = T { g: graph, index: BTreeMap::new(), low: BTreeMap::new(), stack: Vec::new(), on: BTreeSet::new(), out: Vec::new() };
    for v in graph.keys() {
        if !t.index.contains_key(v) {
            visit(&mut t, v);
        }
    }
    t.out.sort();
    t.out
}

#[test]
fn no_two_files_of_the_library_name_each_other_in_a_circle() {
    // A circle of files (strongly connected in the file graph) is a module whose parts
    // cannot be read or changed apart; the fix is a data file of its own for what both
    // sides use (as `oracle::{kind, error, bundle}`, `core::agent::state`,
    // `sim::render::column`).
    let found = circles(&file_graph());
    assert!(found.is_empty(), "file-level circles: {found:?}");
}

/// The order inside `run`, bottom-up (docs/ARCHITECTURE.md, "Inside run"): each file may
/// name only the files before it. The data types (`run`'s mod.rs) first, then the
/// scheduler, the journal and the run's error, the episode driver and the oracle set, the answer layer,
/// the recorder, sets of episodes, the env in another process, the builtin constructor,
/// the replay with its two helpers, and the conformance check of an env on top.
const RUN_ORDER: &[&str] = &[
    "run",
    "run::sched",
    "run::queue",
    "run::journal",
    "run::error",
    "run::prompts",
    "run::builtin_world",
    "run::map_pool",
    "run::drive",
    "run::oracle_set",
    "run::answers",
    "run::record",
    "run::set",
    "run::exec::error",
    "run::exec",
    "run::builtin",
    "run::replay::today",
    "run::replay::env",
    "run::replay::stand",
    "run::replay::verify",
    "run::replay::review",
    "run::replay::fill",
    "run::replay",
    "run::env_check",
];

#[test]
fn inside_run_each_file_names_only_those_below_it() {
    let g = file_graph();
    let run_files: BTreeSet<String> = g.keys().filter(|k| k[0] == "run").map(|k| k.join("::")).collect();
    let listed: BTreeSet<String> = RUN_ORDER.iter().map(|s| s.to_string()).collect();
    assert_eq!(run_files, listed, "RUN_ORDER lists exactly run's files");
    let at = |m: &str| RUN_ORDER.iter().position(|x| *x == m).unwrap();
    let mut wrong = Vec::new();
    for (file, to) in &g {
        let f = file.join("::");
        if file[0] != "run" {
            continue;
        }
        for t in to.iter().filter(|t| t[0] == "run") {
            let t = t.join("::");
            if at(&t) >= at(&f) {
                wrong.push(format!("{f} names {t}, which is not below it"));
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    let doc = std::fs::read_to_string(repo().join("docs/ARCHITECTURE.md")).unwrap();
    let line = doc.lines().find(|l| l.starts_with("Inside `run`, bottom-up:")).expect("docs/ARCHITECTURE.md gives run's order");
    let shown: Vec<&str> = line.split('`').skip(3).step_by(2).collect();
    assert_eq!(shown, RUN_ORDER.iter().map(|s| s.trim_start_matches("run::")).collect::<Vec<_>>()[1..], "{line}");
}

#[test]
fn a_planted_file_circle_is_found() {
    let g: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = [
        (vec!["a".to_string()], BTreeSet::from([vec!["b".to_string()]])),
        (vec!["b".to_string()], BTreeSet::from([vec!["c".to_string()]])),
        (vec!["c".to_string()], BTreeSet::from([vec!["a".to_string()]])),
        (vec!["d".to_string()], BTreeSet::from([vec!["a".to_string()]])),
    ]
    .into_iter()
    .collect();
    assert_eq!(circles(&g), [["a", "b", "c"]]);
}

#[test]
fn the_table_allows_no_circle() {
    // Each layer may import only layers listed above it in the table.
    for (i, (layer, deps)) in LAYERS.iter().enumerate() {
        for d in *deps {
            let j = LAYERS.iter().position(|(l, _)| l == d).unwrap_or_else(|| panic!("{layer}: unknown layer {d}"));
            assert!(j < i, "{layer} may import {d}, which is not below it");
        }
    }
}

#[test]
fn the_architecture_document_shows_the_same_table() {
    let doc = std::fs::read_to_string(repo().join("docs/ARCHITECTURE.md")).unwrap();
    for (layer, deps) in LAYERS {
        let row = doc.lines().find(|l| l.starts_with(&format!("| `{layer}` |"))).unwrap_or_else(|| panic!("no row for `{layer}`"));
        let cell = row.split('|').nth(3).unwrap_or("").trim();
        let listed: Vec<&str> = if cell == "—" { Vec::new() } else { cell.split(',').map(|s| s.trim().trim_matches('`')).collect() };
        assert_eq!(listed, deps.to_vec(), "docs/ARCHITECTURE.md's row for `{layer}`: {row}");
    }
}

/// One planted violation of each kind the text scan missed, and each is caught.
#[test]
fn a_planted_violation_of_each_kind_is_caught() {
    let check = |path: &str, text: &str| check_source(Path::new(path), text);
    // Nested groups: the text scan saw only `oracle` in this.
    assert_eq!(
        check("src/trace/x.rs", "use crate::{oracle::{key, layer}, run::Meta};\n"),
        ["src/trace/x.rs:1: layer `trace` names `run::Meta`, in layer `run`, which the table does not allow"]
    );
    // `super::` out of a nested module into a layer above.
    assert_eq!(
        check("src/oracle/vlm/x.rs", "use super::super::super::core::agent::Policy;\n"),
        ["src/oracle/vlm/x.rs:1: layer `oracle` names `core::agent::Policy`, in layer `core`, which the table does not allow"]
    );
    // Two `super`s from oracle::vlm::x are `oracle`: its own `core` child, not the crate's.
    assert!(check("src/oracle/vlm/x.rs", "use super::super::core::Thing;\n").is_empty());
    // A child module named directly (uniform paths) stays in the layer.
    assert!(check("src/run/mod.rs", "mod replay;\nuse replay::Answers;\n").is_empty());
    // A local named like a child module names no module (it made a circle of
    // core::agent and its `goal` stage, whose approach ends in a `goal` point).
    let named = |text: &str| walk(Path::new("src/core/agent/mod.rs"), text).unwrap().unwrap().2;
    let goal = ["core", "agent", "goal"].map(String::from).to_vec();
    assert!(!named("mod goal;\nfn f() { let goal = 1; g(goal); }\n").iter().any(|n| n.path == goal));
    assert!(named("mod goal;\nfn f() { goal::g(); }\n").iter().any(|n| n.path.starts_with(&goal)));
    // Grouped std imports in the core: both names.
    assert_eq!(
        check("src/core/x.rs", "use std::{fs, time::Instant};\n"),
        [
            "src/core/x.rs:1: the pure core names `Instant`",
            "src/core/x.rs:1: the pure core names `std::fs`",
            "src/core/x.rs:1: the pure core names `std::time`"
        ]
    );
    // A one-line `#[cfg(test)] item;` hides only itself.
    assert_eq!(
        check("src/core/x.rs", "#[cfg(test)] use crate::run::X;\nuse crate::run::Y;\n"),
        ["src/core/x.rs:2: layer `core` names `run::Y`, in layer `run`, which the table does not allow"]
    );
    // Forbidden crates in the core, in a path in code and in a macro's tokens.
    assert_eq!(
        check("src/core/x.rs", "fn f() { let v = nalgebra::Vector2::new(0.0, 1.0); }\n"),
        ["src/core/x.rs:1: the pure core names the crate `nalgebra`"]
    );
    assert_eq!(
        check("src/core/x.rs", "fn f() { let v = vec![rayon::current_num_threads()]; }\n"),
        ["src/core/x.rs:1: the pure core names the crate `rayon`"]
    );
    assert_eq!(
        check("src/oracle/x.rs", "fn f() { println!(\"{}\", crate::eval::x()); }\n"),
        ["src/oracle/x.rs:1: layer `oracle` names `eval::x`, in layer `eval`, which the table does not allow"]
    );
    // A hash map however it is reached.
    assert_eq!(
        check("src/core/x.rs", "use std::collections as c;\nfn f() -> c::HashMap<u8, u8> { todo!() }\n"),
        ["src/core/x.rs:2: the pure core names `HashMap`"]
    );
    // The binary and the benches name layers through histnav::, and only layers.
    assert!(check("src/cli/x.rs", "use histnav::run::set;\n").is_empty());
    assert_eq!(
        check("benches/x.rs", "use histnav::nothing::X;\n"),
        ["benches/x.rs:1: names histnav::nothing, which is no layer of the table"]
    );
    // Comments, strings and unit tests do not count; code after a test module does.
    let fine =
        "// crate::run is mentioned here\nconst U: &str = \"crate::eval\";\n#[cfg(test)]\nmod tests {\n    use crate::run::drive;\n}\n";
    assert!(check("src/core/x.rs", fine).is_empty());
    let after = format!("{fine}fn g() {{ let _ = std::time::Instant::now(); }}\n");
    assert_eq!(
        check("src/core/x.rs", &after),
        ["src/core/x.rs:7: the pure core names `Instant`", "src/core/x.rs:7: the pure core names `std::time`"]
    );
    // A whole test file is test code; a file that does not parse is named.
    assert!(check("src/core/x.rs", "#![cfg(test)]\nuse crate::run::X;\n").is_empty());
    assert!(check("src/core/x.rs", "fn (")[0].contains("does not parse"));
}

/// Every `Result<_, String>` in a file's code outside `#[cfg(test)]`, by line.
fn string_errors(text: &str) -> Vec<usize> {
    struct Find(Vec<usize>);
    impl<'a> Visit<'a> for Find {
        fn visit_item_mod(&mut self, m: &'a syn::ItemMod) {
            if !m.attrs.iter().any(is_cfg_test) {
                syn::visit::visit_item_mod(self, m);
            }
        }
        fn visit_type_path(&mut self, t: &'a syn::TypePath) {
            if let Some(last) = t.path.segments.last() {
                if let (true, syn::PathArguments::AngleBracketed(a)) = (last.ident == "Result", &last.arguments) {
                    let err = a.args.iter().filter_map(|g| if let syn::GenericArgument::Type(t) = g { Some(t) } else { None }).nth(1);
                    if let Some(syn::Type::Path(e)) = err {
                        if e.path.segments.last().is_some_and(|s| s.ident == "String") {
                            self.0.push(last.ident.span().start().line);
                        }
                    }
                }
            }
            syn::visit::visit_type_path(self, t);
        }
    }
    fn is_cfg_test(a: &syn::Attribute) -> bool {
        a.path().is_ident("cfg") && a.parse_args::<syn::Ident>().is_ok_and(|i| i == "test")
    }
    let file = syn::parse_file(text).expect("a file that parses");
    let mut f = Find(Vec::new());
    f.visit_file(&file);
    f.0
}

#[test]
fn no_library_error_is_a_bare_string() {
    // Every library layer answers failure with a typed error that says what failed and on
    // which input; only the binary (`main.rs`, `cli/`) turns errors into text.
    let mut files = Vec::new();
    rust_files(&repo().join("src"), &mut files);
    let mut found = Vec::new();
    for f in files {
        let rel = f.strip_prefix(repo()).unwrap().to_path_buf();
        if rel.starts_with("src/cli") || rel == Path::new("src/main.rs") {
            continue;
        }
        for line in string_errors(&std::fs::read_to_string(&f).unwrap()) {
            found.push(format!("{}:{line}", rel.display()));
        }
    }
    assert!(found.is_empty(), "library code answers errors as String ({}):\n{}", found.len(), found.join("\n"));
}

#[test]
fn a_string_error_is_found_in_a_signature_a_type_and_a_closure_but_not_in_tests() {
    let text = "fn a() -> Result<u8, String> { todo!() }\n\
                type B = std::result::Result<(), std::string::String>;\n\
                fn c() { let _f = |x: u8| -> Result<u8, String> { Ok(x) }; }\n\
                fn d() -> Result<u8, E> { todo!() }\n\
                #[cfg(test)]\nmod tests { fn e() -> Result<(), String> { Ok(()) } }\n";
    assert_eq!(string_errors(text), [1, 2, 3]);
}
