//! The source tree's shape, checked: no import cycle between the modules of any crate, and no
//! function outside tests longer than [`MAX_FN_LINES`] lines.
//!
//! Each crate's `src/` is parsed with `syn`. A module's edges are the modules it names through
//! `crate::…` or `super::…` paths (in `use` items and in expressions and types alike); a name the
//! crate root re-exports is followed to the module that defines it. Edges between a module and its
//! own ancestors or descendants are structure, not dependencies, and are left out; so is the crate
//! root, which is the façade. Items under `#[cfg(test)]` are skipped. `BUOY_STRUCTURE_ROOT` points
//! the check at another checkout, and `BUOY_STRUCTURE_REPORT=1` prints the figures it measured.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use syn::visit::Visit;

/// The longest a function outside tests may be, in lines from its signature to its closing brace.
const MAX_FN_LINES: usize = 120;

/// The crates of the workspace, by directory.
const CRATES: &[&str] = &[
    ".",
    "actor",
    "artifacts",
    "base",
    "cluster",
    "config",
    "dataset",
    "experiment",
    "learner",
    "model",
    "net",
    "plot",
    "proto",
    "python",
    "replay",
    "replay-client",
    "server",
    "sim",
    "winch",
];

/// One module of a crate: its path (`a::b`, the root is empty) and its parsed file.
struct Module {
    path: Vec<String>,
    file: PathBuf,
    ast: syn::File,
}

/// A function found by the walk, with its length.
#[derive(Debug)]
struct LongFn {
    file: PathBuf,
    name: String,
    lines: usize,
}

fn root() -> PathBuf {
    std::env::var_os("BUOY_STRUCTURE_ROOT")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}

fn is_cfg_test(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("cfg")
            && a.parse_args::<syn::Meta>()
                .is_ok_and(|m| m.path().is_ident("test"))
    })
}

fn path_attr(attrs: &[syn::Attribute]) -> Option<String> {
    attrs.iter().find_map(|a| match &a.meta {
        syn::Meta::NameValue(nv) if nv.path.is_ident("path") => match &nv.value {
            syn::Expr::Lit(syn::ExprLit {
                lit: syn::Lit::Str(s),
                ..
            }) => Some(s.value()),
            _ => None,
        },
        _ => None,
    })
}

/// Parses a crate's modules from its root files (`lib.rs`, `main.rs`), following `mod x;`
/// declarations.
fn modules(src: &Path) -> Vec<Module> {
    let mut out = Vec::new();
    for root in ["lib.rs", "main.rs"].map(|f| src.join(f)) {
        if root.exists() {
            load(&root, src, Vec::new(), &mut out);
        }
    }
    out
}

fn load(file: &Path, dir: &Path, path: Vec<String>, out: &mut Vec<Module>) {
    let text = std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let ast = syn::parse_file(&text).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    for item in &ast.items {
        let syn::Item::Mod(m) = item else { continue };
        if m.content.is_some() || is_cfg_test(&m.attrs) {
            continue;
        }
        let name = m.ident.to_string();
        let child = match path_attr(&m.attrs) {
            Some(p) => file.parent().unwrap_or(dir).join(p),
            None if dir.join(format!("{name}.rs")).exists() => dir.join(format!("{name}.rs")),
            None => dir.join(&name).join("mod.rs"),
        };
        let mut child_path = path.clone();
        child_path.push(name.clone());
        load(&child, &dir.join(&name), child_path, out);
    }
    out.push(Module {
        path,
        file: file.to_path_buf(),
        ast,
    });
}

/// Collects the `crate::`/`super::` paths a module names, as absolute segment lists.
struct Uses<'a> {
    here: &'a [String],
    found: Vec<Vec<String>>,
}

impl Uses<'_> {
    fn absolute(&self, segments: &[String]) -> Option<Vec<String>> {
        let mut base: Vec<String> = self.here.to_vec();
        let mut rest = segments;
        match rest.first().map(String::as_str) {
            Some("crate") => {
                base.clear();
                rest = &rest[1..];
            }
            Some("super") => {
                while rest.first().map(String::as_str) == Some("super") {
                    base.pop()?;
                    rest = &rest[1..];
                }
            }
            Some("self") => rest = &rest[1..],
            _ => return None,
        }
        base.extend(rest.iter().cloned());
        Some(base)
    }

    fn add(&mut self, segments: Vec<String>) {
        if let Some(p) = self.absolute(&segments) {
            self.found.push(p);
        }
    }

    fn use_tree(&mut self, prefix: &mut Vec<String>, tree: &syn::UseTree) {
        match tree {
            syn::UseTree::Path(p) => {
                prefix.push(p.ident.to_string());
                self.use_tree(prefix, &p.tree);
                prefix.pop();
            }
            syn::UseTree::Name(n) => {
                let mut full = prefix.clone();
                if n.ident != "self" {
                    full.push(n.ident.to_string());
                }
                self.add(full);
            }
            syn::UseTree::Rename(r) => {
                let mut full = prefix.clone();
                full.push(r.ident.to_string());
                self.add(full);
            }
            syn::UseTree::Glob(_) => self.add(prefix.clone()),
            syn::UseTree::Group(g) => {
                for t in &g.items {
                    self.use_tree(prefix, t);
                }
            }
        }
    }
}

impl<'ast> Visit<'ast> for Uses<'_> {
    fn visit_item_mod(&mut self, m: &'ast syn::ItemMod) {
        // Inline modules other than tests are rare here; their paths are read as the parent's.
        if !is_cfg_test(&m.attrs) {
            syn::visit::visit_item_mod(self, m);
        }
    }
    fn visit_item_fn(&mut self, f: &'ast syn::ItemFn) {
        if !is_cfg_test(&f.attrs) {
            syn::visit::visit_item_fn(self, f);
        }
    }
    fn visit_item_impl(&mut self, i: &'ast syn::ItemImpl) {
        if !is_cfg_test(&i.attrs) {
            syn::visit::visit_item_impl(self, i);
        }
    }
    fn visit_item_use(&mut self, u: &'ast syn::ItemUse) {
        if !is_cfg_test(&u.attrs) {
            self.use_tree(&mut Vec::new(), &u.tree);
        }
    }
    fn visit_path(&mut self, p: &'ast syn::Path) {
        let segments: Vec<String> = p.segments.iter().map(|s| s.ident.to_string()).collect();
        self.add(segments);
        syn::visit::visit_path(self, p);
    }
}

/// What the crate root re-exports: name → the absolute path it stands for.
fn root_exports(root: &Module) -> BTreeMap<String, Vec<String>> {
    let mut uses = Uses {
        here: &root.path,
        found: Vec::new(),
    };
    let mut out = BTreeMap::new();
    for item in &root.ast.items {
        if let syn::Item::Use(u) = item {
            uses.found.clear();
            uses.use_tree(&mut Vec::new(), &u.tree);
            for p in &uses.found {
                if let Some(last) = p.last() {
                    out.insert(last.clone(), p.clone());
                }
            }
        }
    }
    out
}

/// The module graph of one crate: module → the modules it names.
fn graph(mods: &[Module]) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let known: BTreeSet<Vec<String>> = mods.iter().map(|m| m.path.clone()).collect();
    let exports = mods
        .iter()
        .find(|m| m.path.is_empty())
        .map(root_exports)
        .unwrap_or_default();
    // The module that defines what `p` names: the longest known prefix (the root at worst).
    let owner = |p: &[String]| -> Vec<String> {
        let mut p = p.to_vec();
        if p.len() == 1
            && let Some(target) = exports.get(&p[0])
        {
            p = target.clone();
        }
        while !p.is_empty() && !known.contains(&p) {
            p.pop();
        }
        p
    };
    let mut out = BTreeMap::new();
    for m in mods.iter().filter(|m| !m.path.is_empty()) {
        let mut uses = Uses {
            here: &m.path,
            found: Vec::new(),
        };
        uses.visit_file(&m.ast);
        let edges: BTreeSet<Vec<String>> = uses
            .found
            .iter()
            .map(|p| owner(p))
            .filter(|t| !t.is_empty() && !t.starts_with(&m.path) && !m.path.starts_with(t))
            .collect();
        out.insert(m.path.clone(), edges);
    }
    out
}

/// The modules that lie on a cycle, each cycle as a strongly connected component (Tarjan).
fn cycles(g: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Vec<Vec<String>> {
    struct State<'a> {
        g: &'a BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        index: BTreeMap<&'a [String], usize>,
        low: BTreeMap<&'a [String], usize>,
        stack: Vec<&'a [String]>,
        on: BTreeSet<&'a [String]>,
        out: Vec<Vec<String>>,
    }
    fn strong<'a>(s: &mut State<'a>, v: &'a [String]) {
        let i = s.index.len();
        s.index.insert(v, i);
        s.low.insert(v, i);
        s.stack.push(v);
        s.on.insert(v);
        let g = s.g;
        for w in g.get(v).into_iter().flatten() {
            let w = w.as_slice();
            if !g.contains_key(w) {
                continue;
            }
            if !s.index.contains_key(w) {
                strong(s, w);
                let lw = s.low[w];
                let lv = s.low[v];
                s.low.insert(v, lv.min(lw));
            } else if s.on.contains(w) {
                let iw = s.index[w];
                let lv = s.low[v];
                s.low.insert(v, lv.min(iw));
            }
        }
        if s.low[v] == s.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on.remove(w);
                comp.push(w.join("::"));
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                comp.sort();
                s.out.push(comp);
            }
        }
    }
    let mut s = State {
        g,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        out: Vec::new(),
    };
    for v in g.keys() {
        if !s.index.contains_key(v.as_slice()) {
            strong(&mut s, v);
        }
    }
    s.out
}

/// Every function outside tests and its length in lines.
struct Fns<'a> {
    file: &'a Path,
    found: Vec<LongFn>,
}

impl Fns<'_> {
    fn record(&mut self, name: &syn::Ident, span: proc_macro2::Span) {
        let lines = span.end().line + 1 - span.start().line;
        self.found.push(LongFn {
            file: self.file.to_path_buf(),
            name: name.to_string(),
            lines,
        });
    }
}

impl<'ast> Visit<'ast> for Fns<'_> {
    fn visit_item_mod(&mut self, m: &'ast syn::ItemMod) {
        if !is_cfg_test(&m.attrs) {
            syn::visit::visit_item_mod(self, m);
        }
    }
    fn visit_item_fn(&mut self, f: &'ast syn::ItemFn) {
        if !is_cfg_test(&f.attrs) {
            use syn::spanned::Spanned;
            self.record(&f.sig.ident, f.span());
            syn::visit::visit_item_fn(self, f);
        }
    }
    fn visit_impl_item_fn(&mut self, f: &'ast syn::ImplItemFn) {
        if !is_cfg_test(&f.attrs) {
            use syn::spanned::Spanned;
            self.record(&f.sig.ident, f.span());
            syn::visit::visit_impl_item_fn(self, f);
        }
    }
    fn visit_item_impl(&mut self, i: &'ast syn::ItemImpl) {
        if !is_cfg_test(&i.attrs) {
            syn::visit::visit_item_impl(self, i);
        }
    }
}

/// All crates' modules, parsed once.
fn workspace() -> Vec<(String, Vec<Module>)> {
    let root = root();
    CRATES
        .iter()
        .filter(|c| root.join(c).join("src").exists())
        .map(|c| (c.to_string(), modules(&root.join(c).join("src"))))
        .collect()
}

fn report() -> bool {
    std::env::var("BUOY_STRUCTURE_REPORT").is_ok_and(|v| v == "1")
}

#[test]
fn no_crate_has_an_import_cycle_between_its_modules() {
    let mut found = Vec::new();
    for (name, mods) in workspace() {
        let g = graph(&mods);
        let cyc = cycles(&g);
        if report() {
            let on: usize = cyc.iter().map(Vec::len).sum();
            eprintln!("{name}: {} modules, {on} on a cycle: {cyc:?}", g.len());
            for comp in &cyc {
                for (m, edges) in &g {
                    let m = m.join("::");
                    if comp.contains(&m) {
                        let inside: Vec<String> = edges
                            .iter()
                            .map(|e| e.join("::"))
                            .filter(|e| comp.contains(e))
                            .collect();
                        eprintln!("    {m} → {}", inside.join(", "));
                    }
                }
            }
        }
        found.extend(
            cyc.into_iter()
                .map(|c| format!("{name}: {}", c.join(" ↔ "))),
        );
    }
    assert!(
        found.is_empty(),
        "import cycles between modules:\n{}",
        found.join("\n")
    );
}

#[test]
fn no_function_outside_tests_is_over_the_limit() {
    let mut all = Vec::new();
    let mut lines_per_crate = Vec::new();
    for (name, mods) in workspace() {
        let mut lines = 0;
        for m in &mods {
            lines += std::fs::read_to_string(&m.file)
                .map(|t| t.lines().count())
                .unwrap_or(0);
            let mut f = Fns {
                file: &m.file,
                found: Vec::new(),
            };
            f.visit_file(&m.ast);
            all.extend(f.found);
        }
        lines_per_crate.push((name, mods.len(), lines));
    }
    all.sort_by_key(|f| std::cmp::Reverse(f.lines));
    if report() {
        for (name, mods, lines) in &lines_per_crate {
            eprintln!("{name}: {mods} modules, {lines} lines");
        }
        for f in all.iter().take(10) {
            eprintln!("{:>4} lines  {} ({})", f.lines, f.name, f.file.display());
        }
    }
    let long: Vec<String> = all
        .iter()
        .filter(|f| f.lines > MAX_FN_LINES)
        .map(|f| format!("{} lines: {} in {}", f.lines, f.name, f.file.display()))
        .collect();
    assert!(
        long.is_empty(),
        "functions over {MAX_FN_LINES} lines:\n{}",
        long.join("\n")
    );
}

#[test]
fn the_check_sees_a_cycle_and_a_long_function_when_there_is_one() {
    let a: syn::File = syn::parse_quote! { use crate::b::B; pub struct A; };
    let b: syn::File = syn::parse_quote! { pub struct B(crate::a::A); };
    let c: syn::File = syn::parse_quote! { use super::a::A; };
    let mods = vec![
        Module {
            path: vec!["a".into()],
            file: "a.rs".into(),
            ast: a,
        },
        Module {
            path: vec!["b".into()],
            file: "b.rs".into(),
            ast: b,
        },
        Module {
            path: vec!["c".into()],
            file: "c.rs".into(),
            ast: c,
        },
    ];
    let g = graph(&mods);
    assert_eq!(
        g[&vec!["c".to_string()]],
        BTreeSet::from([vec!["a".to_string()]])
    );
    assert_eq!(cycles(&g), vec![vec!["a".to_string(), "b".to_string()]]);

    let body: String = (0..MAX_FN_LINES)
        .map(|i| format!("let _x{i} = {i};\n"))
        .collect();
    let text = format!("fn long() {{\n{body}}}\n#[cfg(test)]\nfn skipped() {{\n{body}}}\n");
    let file = syn::parse_file(&text).expect("parses");
    let mut f = Fns {
        file: Path::new("x.rs"),
        found: Vec::new(),
    };
    f.visit_file(&file);
    assert_eq!(f.found.len(), 1);
    assert_eq!(
        (f.found[0].name.as_str(), f.found[0].lines),
        ("long", MAX_FN_LINES + 2)
    );
}
