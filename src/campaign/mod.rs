//! The paper's experiment on the twin (Sec. 4.2) and the outputs that go with it.

pub mod plots;
pub mod protocol;
pub mod report;
