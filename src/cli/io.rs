//! Reading inputs and writing outputs safely.

use anyhow::{Context, Result, bail};
use std::io::Read;
use std::path::{Path, PathBuf};

/// Spans are 32-bit: no G-code program comes near this, and refusing is better than wrapping.
const MAX_INPUT_BYTES: u64 = u32::MAX as u64;

/// Reads a file, or standard input for `-`. Returns the display name and the bytes.
pub fn read_input(path: &Path) -> Result<(String, Vec<u8>)> {
    let mut bytes = Vec::new();
    let name = if path.as_os_str() == "-" {
        std::io::stdin()
            .lock()
            .take(MAX_INPUT_BYTES + 1)
            .read_to_end(&mut bytes)
            .context("cannot read standard input")?;
        "<stdin>".to_string()
    } else {
        let f =
            std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
        f.take(MAX_INPUT_BYTES + 1)
            .read_to_end(&mut bytes)
            .with_context(|| format!("cannot read {}", path.display()))?;
        path.display().to_string()
    };
    if bytes.len() as u64 > MAX_INPUT_BYTES {
        bail!("{name} is larger than 4 GiB, which feedopt does not accept");
    }
    Ok((name, bytes))
}

/// Writes `bytes` to `path` atomically (see [`feedopt::fsio::write_atomically`]).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(feedopt::fsio::write_atomically(path, bytes)?)
}

/// `f(i, &items[i])` for every item on up to `threads` threads, taking items in order as
/// threads come free; the results in item order (`None` only for an item whose thread died).
pub fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    f: impl Fn(usize, &T) -> R + Sync,
) -> Vec<Option<R>> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<R>>> =
        items.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, items.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(item) = items.get(i) else { break };
                    let r = f(i, item);
                    if let Ok(mut slot) = results[i].lock() {
                        *slot = Some(r);
                    }
                }
            });
        }
    });
    results
        .into_iter()
        .map(|m| m.into_inner().ok().flatten())
        .collect()
}

/// The path as the file system resolves it, for comparing paths: the file's own canonical
/// path when it exists, else its parent's (which must exist) joined with its name.
fn resolved(path: &Path) -> Result<PathBuf> {
    if let Ok(p) = path.canonicalize() {
        return Ok(p);
    }
    let name = path
        .file_name()
        .with_context(|| format!("{} names no file", path.display()))?;
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let dir = parent.canonicalize().with_context(|| {
        format!(
            "cannot write {}: its folder {} does not exist",
            path.display(),
            parent.display()
        )
    })?;
    Ok(dir.join(name))
}

/// Refuses, before any long work, outputs that would fail or destroy something: an output
/// given twice, an output that is one of the inputs, and an output whose folder does not
/// exist or cannot be written. `-` (standard input or output) is never compared. Outputs
/// that are folders (created by the command) are checked by their parent.
/// Options not given are `None`.
pub fn check_outputs(inputs: &[Option<&Path>], outputs: &[(&str, Option<&Path>)]) -> Result<()> {
    let is_std = |p: &Path| p.as_os_str() == "-";
    let mut ins = Vec::new();
    for p in inputs.iter().flatten().filter(|p| !is_std(p)) {
        if let Ok(c) = p.canonicalize() {
            ins.push((p, c));
        }
    }
    let mut seen: Vec<(&str, PathBuf)> = Vec::new();
    let given = outputs.iter().filter_map(|&(f, p)| Some((f, p?)));
    for (flag, p) in given.filter(|(_, p)| !is_std(p)) {
        let r = resolved(p)?;
        if let Some((other, _)) = seen.iter().find(|(_, q)| *q == r) {
            bail!(
                "{flag} and {other} are the same file {}: give each output its own path",
                p.display()
            );
        }
        if let Some((input, _)) = ins.iter().find(|(_, q)| *q == r) {
            bail!(
                "{flag} {} is the input {}: write the output to another path",
                p.display(),
                input.display()
            );
        }
        // An existing folder (a command's output directory) is written into.
        let dir = if r.is_dir() {
            r.as_path()
        } else {
            r.parent().unwrap_or(Path::new("/"))
        };
        let probe = tempfile_probe(dir);
        if let Err(e) = probe {
            bail!("cannot write {flag} {}: {e}", p.display());
        }
        seen.push((flag, r));
    }
    Ok(())
}

/// Creates and removes an empty file in `dir`: the only sure test that it is writable.
fn tempfile_probe(dir: &Path) -> std::io::Result<()> {
    let probe = dir.join(format!(".feedopt-write-test-{}", std::process::id()));
    std::fs::File::create(&probe)?;
    std::fs::remove_file(&probe)
}
