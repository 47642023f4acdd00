//! All integration tests, compiled into one test binary.

mod budget;
mod campaign;
mod cli;
mod common;
mod controller;
mod corpus;
mod diff;
mod first_hour;
mod freecad;
mod grammar;
mod interp_props;
mod learn;
mod learn_twin;
mod limits;
mod lp;
mod optimize;
mod oracle;
mod passes;
mod readme;
mod repost;
mod rewrite;
mod roundtrip;
mod rs274;
mod run;
mod samples;
mod twin;
