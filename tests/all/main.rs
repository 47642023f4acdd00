//! All integration tests, compiled into one test binary.

mod cli;
mod common;
mod corpus;
mod grammar;
mod rewrite;
mod roundtrip;
mod rs274;
