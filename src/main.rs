//! The `feedopt` command: a thin layer over the library. Only this binary knows files, exit
//! codes and clap.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    match cli::run() {
        Ok(code) => code,
        Err(err) => {
            // A closed pipe (`feedopt segments x.nc | head`) is the reader's choice, not a
            // failure.
            if err.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
            }) {
                return ExitCode::SUCCESS;
            }
            eprintln!("feedopt: error: {err:#}");
            ExitCode::from(2)
        }
    }
}
