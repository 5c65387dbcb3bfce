//! The docs cannot drift from the tree and the command line: every repository path that
//! `README.md` and `docs/*.md` name in code exists, and every `buoy` command line they show
//! names subcommands and flags that the CLI's own definitions (`buoy::cli`) accept.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use clap::CommandFactory;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// README.md, docs/*.md and the READMEs beside the code.
fn documents() -> Vec<PathBuf> {
    let r = root();
    let mut out = vec![
        r.join("README.md"),
        r.join("python/README.md"),
        r.join("deploy/README.md"),
        r.join("bench/README.md"),
    ];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(r.join("docs"))
        .expect("docs/")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    out.extend(docs);
    out
}

/// The text inside backticks (inline spans and fenced blocks), line by line with the line's
/// number: what the docs show as code.
fn code_spans(text: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut fenced = false;
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            out.push((i + 1, line.to_string()));
            continue;
        }
        let mut parts = line.split('`');
        parts.next();
        while let Some(code) = parts.next() {
            out.push((i + 1, code.to_string()));
            parts.next();
        }
    }
    out
}

/// The repository's top-level names (what a path must start with to be one of its paths).
fn top_level() -> BTreeSet<String> {
    std::fs::read_dir(root())
        .expect("root")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != "target" && n != "runs" && !n.starts_with(".git"))
        .collect()
}

/// Path-like words of a code span whose first component is one of the repository's top-level
/// names: `sim/src/env.rs`, `docs/`, `learner/src/sac/mod.rs:290` (the line number dropped).
fn paths_in(code: &str, top: &BTreeSet<String>) -> Vec<String> {
    code.split(|c: char| c.is_whitespace() || "()[]{},;\"'=|<>".contains(c))
        .filter_map(|w| {
            let w = w.trim_end_matches(['.', ':']);
            let w = w.split(':').next().unwrap_or(w);
            let first = w.split('/').next()?;
            let is_path = w.contains('/') || w.ends_with(".md") || w.ends_with(".toml");
            (is_path && top.contains(first) && !w.contains('*') && !w.contains('…'))
                .then(|| w.to_string())
        })
        .collect()
}

/// The files `.gitignore` names by their path (`/deploy/k8s/auth-token`): ones the docs tell a
/// user to make, never committed.
fn made_by_the_user() -> Vec<String> {
    std::fs::read_to_string(root().join(".gitignore"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| l.strip_prefix('/'))
        .map(|l| l.trim_end_matches('/').to_string())
        .collect()
}

#[test]
fn every_repository_path_the_docs_name_exists() {
    let top = top_level();
    let user_made = made_by_the_user();
    let mut missing = Vec::new();
    let mut checked = 0;
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).expect("readable");
        let here = doc.parent().unwrap_or(Path::new(".")).to_path_buf();
        for (line, code) in code_spans(&text) {
            for p in paths_in(&code, &top) {
                checked += 1;
                let found = root().join(&p).exists() || here.join(&p).exists();
                if !found && !user_made.iter().any(|u| p.trim_end_matches('/') == u) {
                    missing.push(format!("{}:{line}: {p}", rel(&doc)));
                }
            }
        }
    }
    assert!(
        checked > 100,
        "only {checked} paths found: the scan is broken"
    );
    assert!(
        missing.is_empty(),
        "named but absent:\n{}",
        missing.join("\n")
    );
}

fn rel(p: &Path) -> String {
    p.strip_prefix(root()).unwrap_or(p).display().to_string()
}

/// The `buoy` command lines of a document: each from `buoy` (or `cargo run --release --`) to
/// the end of its line, with `\`-continued lines joined.
fn command_lines(text: &str) -> Vec<(usize, String)> {
    let spans = code_spans(text);
    let mut out = Vec::new();
    let mut i = 0;
    while i < spans.len() {
        let line = spans[i].0;
        let mut code = spans[i].1.clone();
        let mut last = line;
        while code.trim_end().ends_with('\\') && i + 1 < spans.len() && spans[i + 1].0 == last + 1 {
            code = format!(
                "{} {}",
                code.trim_end().trim_end_matches('\\'),
                spans[i + 1].1
            );
            last += 1;
            i += 1;
        }
        let code = code.replace("cargo run --release --", "buoy");
        let code = code.split('#').next().unwrap_or("").to_string();
        let words: Vec<&str> = code.split_whitespace().collect();
        for (k, w) in words.iter().enumerate() {
            if *w == "buoy" || w.ends_with("/buoy") {
                // To the end of the line, or of this command of a pipeline.
                let rest: Vec<&str> = words[k + 1..]
                    .iter()
                    .copied()
                    .take_while(|w| !["&&", "||", "|", ";"].contains(w))
                    .collect();
                out.push((line, rest.join(" ")));
            }
        }
        i += 1;
    }
    out
}

/// Checks one command line against the CLI: its subcommands, then every `--flag` in it.
fn check_command(cmd: &clap::Command, line: &str) -> Result<(), String> {
    let mut words = line.split_whitespace().peekable();
    let mut at = cmd.clone();
    let mut path = vec!["buoy".to_string()];
    while let Some(w) = words.peek() {
        let w = w.trim_matches(|c| c == '`' || c == ',');
        if w.starts_with('-') || w.starts_with('<') || w.starts_with('[') || w.is_empty() {
            break;
        }
        if w == "…" || w == "..." {
            // A placeholder for any command: its flags cannot be checked.
            return Ok(());
        }
        match at.find_subcommand(w) {
            Some(sub) => {
                path.push(w.to_string());
                at = sub.clone();
                words.next();
            }
            None if at.get_subcommands().next().is_some() && path.len() == 1 => {
                // `buoy` followed by a word that names no command: prose, or a mistake.
                if w.chars().all(|c| c.is_ascii_lowercase()) {
                    return Err(format!("`buoy {w}` is not a command"));
                }
                return Ok(());
            }
            None => break,
        }
    }
    for w in words {
        let flag = w.trim_start_matches(['[', '(']);
        let Some(name) = flag.strip_prefix("--") else {
            continue;
        };
        let name: String = name
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
            .collect();
        if name.is_empty() || name == "help" {
            continue;
        }
        if !at
            .get_arguments()
            .any(|a| a.get_long() == Some(name.as_str()))
        {
            return Err(format!("`{}` has no flag --{name}", path.join(" ")));
        }
    }
    Ok(())
}

#[test]
fn every_command_line_the_docs_show_is_one_the_cli_accepts() {
    let cmd = buoy::cli::Cli::command();
    let mut wrong = Vec::new();
    let mut checked = 0;
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).expect("readable");
        for (line, command) in command_lines(&text) {
            checked += 1;
            if let Err(e) = check_command(&cmd, &command) {
                wrong.push(format!("{}:{line}: {e} (in `buoy {command}`)", rel(&doc)));
            }
        }
    }
    assert!(
        checked > 50,
        "only {checked} command lines found: the scan is broken"
    );
    assert!(wrong.is_empty(), "the CLI refuses:\n{}", wrong.join("\n"));
}

#[test]
fn the_checks_see_a_missing_path_and_a_wrong_flag() {
    let top = top_level();
    assert_eq!(
        paths_in("see sim/src/nowhere.rs:12 and docs/", &top),
        ["sim/src/nowhere.rs", "docs/"]
    );
    let cmd = buoy::cli::Cli::command();
    assert!(check_command(&cmd, "train --preset continuous --seed 3").is_ok());
    assert!(check_command(&cmd, "train --no-such-flag").is_err());
    assert!(check_command(&cmd, "sim rollout --controller cem --mpc-horizon 2").is_ok());
    assert!(check_command(&cmd, "trian --seed 1").is_err());
}

/// Every `.toml` under `dir`, recursively.
fn config_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("readable folder") {
        let path = entry.expect("entry").path();
        if path.is_dir() {
            config_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "toml") {
            out.push(path);
        }
    }
}

#[test]
fn every_config_file_the_docs_and_the_deployment_keep_still_reads() {
    // The experiments' configs include full dumps written before the budget became one key
    // (`[train] env_steps`): they read as today's (`[learner] max_env_steps`).
    let mut files = Vec::new();
    config_files(&root().join("docs"), &mut files);
    config_files(&root().join("deploy/config"), &mut files);
    assert!(files.len() > 30, "{} config files", files.len());
    for f in &files {
        let text = std::fs::read_to_string(f).expect("readable");
        let cfg =
            buoy_config::Config::from_toml_over(buoy_config::Config::default(), &text, &rel(f));
        assert!(
            cfg.is_ok(),
            "{}: {}",
            rel(f),
            cfg.err().map(|e| e.to_string()).unwrap_or_default()
        );
    }
    let quick = std::fs::read_to_string(root().join("docs/experiments/quick/train.toml"))
        .expect("the quick experiment's config");
    let cfg = buoy_config::Config::from_toml_over(buoy_config::Config::default(), &quick, "quick")
        .expect("reads");
    assert_eq!(
        cfg.learner.max_env_steps,
        Some(150_000),
        "its [train] env_steps"
    );
}
