//! The shared corpus of real programs: lossless round trip, and which files parse cleanly.

use crate::common::{corpus, dialect_fixtures};
use feedopt::syntax;

#[test]
fn every_corpus_file_prints_back_byte_for_byte() {
    let Some(c) = corpus("every_corpus_file_prints_back_byte_for_byte") else {
        return;
    };
    for rel in c.files() {
        round_trip(&rel.display().to_string(), &c.read(&rel));
    }
}

#[test]
fn every_dialect_fixture_prints_back_byte_for_byte() {
    for (name, bytes) in dialect_fixtures() {
        round_trip(&name, &bytes);
    }
}

/// The tree prints back to the input byte for byte, and parsing the print gives the tree.
fn round_trip(name: &str, bytes: &[u8]) {
    let prog = syntax::parse(bytes);
    assert!(prog.print() == bytes, "{name} does not print back");
    let again = syntax::parse(&prog.print());
    assert!(again == prog, "{name}: parse(print(tree)) differs");
    for d in prog.diagnostics() {
        println!("{}", d.render(name, bytes));
    }
}
