//! The shared corpus of real programs: lossless round trip, and which files parse cleanly.

use crate::common::{corpus_dir, corpus_files};
use feedopt::syntax;

#[test]
fn every_corpus_file_prints_back_byte_for_byte() {
    for rel in corpus_files() {
        let bytes = std::fs::read(corpus_dir().join(&rel)).unwrap();
        let prog = syntax::parse(&bytes);
        assert!(
            prog.print() == bytes,
            "{} does not print back",
            rel.display()
        );
        let again = syntax::parse(&prog.print());
        assert!(
            again == prog,
            "{}: parse(print(tree)) differs",
            rel.display()
        );
        for d in prog.diagnostics() {
            println!("{}", d.render(&rel.display().to_string(), &bytes));
        }
    }
}
