//! File output that never leaves a half-written file behind.

use std::io::{Error, Write};
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename, so
/// the destination is either the old file or the complete new one, never half-written. The
/// temporary name carries the process and thread, so parallel writers never share one.
/// Errors name the path.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let Some(file_name) = path.file_name() else {
        return Err(Error::other(format!(
            "{} is not a file path",
            path.display()
        )));
    };
    let thread = format!("{:?}", std::thread::current().id());
    let thread: String = thread.chars().filter(char::is_ascii_digit).collect();
    let tmp = dir.join(format!(
        ".{}.feedopt-{}-{thread}.tmp",
        file_name.to_string_lossy(),
        std::process::id()
    ));
    let with_path = |what: &str, p: &Path, e: Error| {
        Error::new(e.kind(), format!("cannot {what} {}: {e}", p.display()))
    };
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(|e| with_path("create", &tmp, e))?;
        f.write_all(bytes)
            .map_err(|e| with_path("write", &tmp, e))?;
        f.sync_all().ok();
        std::fs::rename(&tmp, path).map_err(|e| with_path("move the output into place at", path, e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_whole_or_not_at_all() {
        let dir = std::env::temp_dir().join(format!("feedopt-fsio-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("out.txt");
        write_atomically(&file, b"one").unwrap();
        write_atomically(&file, b"two").unwrap();
        assert_eq!(std::fs::read(&file).unwrap(), b"two");
        let e = write_atomically(&dir.join("missing/out.txt"), b"x").unwrap_err();
        assert!(e.to_string().contains("missing"), "{e}");
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            1,
            "no temporary file left"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
