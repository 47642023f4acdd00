//! All integration tests, compiled into one test binary.

mod cli;
mod common;
mod corpus;
mod grammar;
mod interp_props;
mod optimize;
mod passes;
mod rewrite;
mod roundtrip;
mod rs274;
mod samples;
