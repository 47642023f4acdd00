//! Helpers shared by the integration tests (and the parse benchmark): where the shared corpus
//! of real G-code is, and what to do when it is not there.
//!
//! The corpus (`../shared/corpus`, beside the checkout) is not part of the repository: a fresh
//! clone has no such folder. A test that needs it asks [`corpus`] first, which without it
//! prints that the test was skipped and why and returns `None`; every behaviour such a test
//! covers is also covered by fixtures of our own in `tests/data/`. CI (`.ci/run`) sets
//! `FEEDOPT_REQUIRE_CORPUS=1`, under which a missing corpus fails the test instead, so CI
//! cannot skip the corpus tests silently.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// The environment variable under which a missing corpus is a test failure.
pub const REQUIRE_CORPUS: &str = "FEEDOPT_REQUIRE_CORPUS";

/// The shared corpus, found beside the checkout.
pub struct Corpus {
    pub dir: PathBuf,
}

/// The corpus, or `None` after telling on standard error that `test` is skipped and why.
/// Panics (fails the test) instead when `FEEDOPT_REQUIRE_CORPUS=1`.
pub fn corpus(test: &str) -> Option<Corpus> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus");
    if dir.is_dir() {
        return Some(Corpus { dir });
    }
    let why = format!(
        "{test}: skipped on the shared corpus of real G-code: it is not at {} (it sits \
         beside the checkout and is not part of the repository; the fixtures in tests/data/ \
         cover the same behaviours)",
        dir.display()
    );
    assert!(
        std::env::var(REQUIRE_CORPUS).as_deref() != Ok("1"),
        "{REQUIRE_CORPUS}=1 but {why}"
    );
    // Straight to standard error, past the test harness's capture, so that `cargo test`
    // shows it for a test that passes.
    let _ = writeln!(std::io::stderr(), "{why}");
    None
}

impl Corpus {
    /// The path of a corpus file.
    pub fn path(&self, rel: impl AsRef<Path>) -> PathBuf {
        self.dir.join(rel)
    }

    /// The bytes of a corpus file.
    pub fn read(&self, rel: impl AsRef<Path>) -> Vec<u8> {
        let p = self.path(rel);
        std::fs::read(&p).unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()))
    }

    /// Every G-code file of the corpus (everything but SOURCES.md), sorted, as paths relative
    /// to the corpus directory.
    pub fn files(&self) -> Vec<PathBuf> {
        let mut out = Vec::new();
        walk(&self.dir, &self.dir, &mut out);
        out.sort();
        assert!(
            !out.is_empty(),
            "no corpus files under {}",
            self.dir.display()
        );
        out
    }
}

fn walk(dir: &Path, root: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(&p, root, out);
        } else if p.file_name().is_some_and(|n| n != "SOURCES.md")
            && let Ok(rel) = p.strip_prefix(root)
        {
            out.push(rel.to_path_buf());
        }
    }
}

/// Our own programs in the styles of the CAM posts and controllers the corpus comes from
/// (`tests/data/dialects`), as (file name, bytes), sorted by name.
pub fn dialect_fixtures() -> Vec<(String, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/dialects");
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x != "md"))
        .map(|p| {
            let name = p.file_name().map_or_else(String::new, |n| {
                format!("tests/data/dialects/{}", n.to_string_lossy())
            });
            let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (name, bytes)
        })
        .collect();
    out.sort();
    assert!(
        out.len() >= 8,
        "{} fixtures in {}",
        out.len(),
        dir.display()
    );
    out
}

/// One dialect fixture's bytes, by file name.
pub fn dialect_fixture(name: &str) -> Vec<u8> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/dialects")
        .join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}
