//! All integration tests, compiled into one test binary.

mod common;
mod corpus;
