//! The README's examples, run as a new user would run them: every fenced block after a
//! `<!-- readme-test -->` comment (`<!-- readme-test exit=N -->` when its commands exit N) is
//! run in order, in one scratch directory holding a copy of `samples/` and of
//! `tests/data/dialects/`, with `feedopt` on the PATH. In a block, a line starting with `$ `
//! is a command (a trailing `\` continues it), the lines after it are what it prints (standard
//! output and error together), and `…` stands for lines left out. Every other line must be
//! printed, in that order, and the command must exit as marked. Blocks of commands that take
//! more than a few seconds (`demo`, a whole part's `optimize` or `simulate`, `oracle`) are
//! not marked, so this stays cheap.

use std::path::{Path, PathBuf};
use std::process::Command;

const MARK: &str = "<!-- readme-test";

/// One command of the README with what it must print and its exit code.
#[derive(Debug)]
struct Example {
    /// 1-based README line of the command.
    line: usize,
    command: String,
    expected: Vec<String>,
    exit: i32,
}

/// The exit code a marker line states (`exit=N`), 0 when it states none.
fn marked_exit(marker: &str) -> i32 {
    marker
        .split_whitespace()
        .find_map(|w| w.strip_prefix("exit="))
        .and_then(|n| n.trim_end_matches("-->").parse().ok())
        .unwrap_or(0)
}

/// The commands of the marked blocks, in README order.
fn examples(readme: &str) -> Vec<Example> {
    let lines: Vec<&str> = readme.lines().collect();
    let mut out: Vec<Example> = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        if !lines[i].trim_start().starts_with(MARK) {
            i += 1;
            continue;
        }
        let exit = marked_exit(lines[i]);
        i += 1;
        assert!(
            lines.get(i).is_some_and(|l| l.starts_with("```")),
            "README.md:{}: a readme-test mark must stand right before a fenced block",
            i
        );
        i += 1;
        let mut continued = false;
        while i < lines.len() && !lines[i].starts_with("```") {
            let l = lines[i];
            if continued {
                let last = out.last_mut().expect("a continued command");
                last.command.push('\n');
                last.command.push_str(l);
                continued = l.ends_with('\\');
            } else if let Some(cmd) = l.strip_prefix("$ ") {
                out.push(Example {
                    line: i + 1,
                    command: cmd.to_string(),
                    expected: Vec::new(),
                    exit,
                });
                continued = l.ends_with('\\');
            } else if let Some(last) = out.last_mut() {
                last.expected.push(l.to_string());
            }
            i += 1;
        }
        i += 1;
    }
    out
}

/// Does a printed line match an expected one? Within a line, `…` stands for any text.
fn line_matches(want: &str, got: &str) -> bool {
    let parts: Vec<&str> = want.split('…').collect();
    if parts.len() == 1 {
        return got == want;
    }
    let (first, last) = (parts[0], parts[parts.len() - 1]);
    if !got.starts_with(first) || got.len() < first.len() + last.len() {
        return false;
    }
    let mut rest = &got[first.len()..];
    for part in &parts[1..parts.len() - 1] {
        match rest.find(part) {
            Some(k) => rest = &rest[k + part.len()..],
            None => return false,
        }
    }
    rest.ends_with(last)
}

/// Does `actual` hold every expected line in order? A line that is only `…` stands for any
/// number of lines.
fn printed_in_order(expected: &[String], actual: &str) -> Result<(), String> {
    let mut rest = actual.lines().map(str::trim_end);
    for want in expected.iter().map(|l| l.trim_end()).filter(|l| *l != "…") {
        if !rest.any(|got| line_matches(want, got)) {
            return Err(format!("missing or out of order: {want:?}"));
        }
    }
    Ok(())
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

#[test]
fn readme_examples_run_as_shown() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let examples = examples(&readme);
    assert!(examples.len() >= 12, "{} examples marked", examples.len());
    let dir = crate::run::tmp_dir("readme", "examples");
    copy_dir(&root.join("samples"), &dir.join("samples"));
    copy_dir(
        &root.join("tests/data/dialects"),
        &dir.join("tests/data/dialects"),
    );
    let bin_dir: PathBuf = Path::new(env!("CARGO_BIN_EXE_feedopt"))
        .parent()
        .unwrap()
        .to_path_buf();
    let path = std::env::join_paths(std::iter::once(bin_dir).chain(std::env::split_paths(
        &std::env::var_os("PATH").unwrap_or_default(),
    )))
    .unwrap();
    let mut failures = Vec::new();
    for ex in &examples {
        let out = Command::new("sh")
            .arg("-c")
            .arg(format!("{{ {}\n}} 2>&1", ex.command))
            .current_dir(&dir)
            .env("PATH", &path)
            .output()
            .unwrap();
        let printed = String::from_utf8_lossy(&out.stdout);
        let code = out.status.code().unwrap_or(-1);
        if code != ex.exit {
            failures.push(format!(
                "README.md:{}: `{}` exited {code}, the README says {}:\n{printed}",
                ex.line, ex.command, ex.exit
            ));
        } else if let Err(e) = printed_in_order(&ex.expected, &printed) {
            failures.push(format!(
                "README.md:{}: `{}`: {e}; it printed:\n{printed}",
                ex.line, ex.command
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn readme_blocks_are_read_as_commands_and_output() {
    let text = "x\n<!-- readme-test exit=1 -->\n```text\n$ feedopt a \\\n    --b\nout 1\n…\nout 2\n```\n\n<!-- readme-test -->\n```sh\n$ feedopt c\n```\n";
    let ex = examples(text);
    assert_eq!(ex.len(), 2);
    assert_eq!(ex[0].command, "feedopt a \\\n    --b");
    assert_eq!(ex[0].expected, ["out 1", "…", "out 2"]);
    assert_eq!((ex[0].exit, ex[0].line), (1, 4));
    assert_eq!((ex[1].exit, ex[1].expected.len()), (0, 0));
    assert!(printed_in_order(&ex[0].expected, "out 1\nmore\nout 2\n").is_ok());
    assert!(printed_in_order(&ex[0].expected, "out 2\nout 1\n").is_err());
    assert!(line_matches(
        "cycle 1.5 s, computed in … s, 3 windows",
        "cycle 1.5 s, computed in 0.2 s, 3 windows"
    ));
    assert!(!line_matches(
        "cycle 1.5 s, computed in … s",
        "cycle 1.6 s, computed in 0.2 s"
    ));
    assert!(line_matches("a … b … c", "a x b y c") && !line_matches("a … b … c", "a x c"));
}

#[test]
fn readme_states_each_commands_optimizer_default() {
    // The README says plainly that the defaults differ; `--help` is what the code does.
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"))
        .unwrap()
        .replace('\n', " ");
    assert!(
        readme.contains(
            "`optimize` defaults to `--optimizer slp` (the paper's windowed SLP); `campaign`, \
             `demo` and `oracle` default to `--optimizer caps`"
        ),
        "the README no longer states the optimizers' defaults"
    );
    for (command, default) in [
        ("optimize", "slp"),
        ("campaign", "caps"),
        ("demo", "caps"),
        ("oracle", "caps"),
    ] {
        let out = crate::run::feedopt(&[command, "--help"], None);
        let help = crate::run::text(&out.stdout);
        let after = help
            .split("--optimizer <")
            .nth(1)
            .unwrap_or_else(|| panic!("{command} has no --optimizer"));
        let first_default = after.split("[default: ").nth(1).unwrap_or("");
        assert!(
            first_default.starts_with(&format!("{default}]")),
            "{command}: {}",
            &first_default[..first_default.len().min(20)]
        );
    }
}
