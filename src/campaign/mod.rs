//! The paper's experiment on the twin (Sec. 4.2): the protocol that says which pass runs at
//! which feed, the loop that executes, measures and learns pass by pass, its report and its
//! charts, and the oracle yardstick the optimizer is measured against.

pub mod oracle;
pub mod plots;
pub mod protocol;
pub mod report;
pub mod run;

pub use protocol::{Mode, Strategy};
