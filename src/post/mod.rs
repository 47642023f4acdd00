//! Post: writing programs back, and comparing them.
//!
//! [`fwords`] is the low-level editor: it sets or scales F words in the program's own number
//! style and proves nothing else moved. [`feeds`] sets per-block feeds in mm/min. [`profile`]
//! turns an optimized feed profile along a pass into per-block feeds, [`split`] divides long
//! blocks of a pass so the feed can follow the profile. [`diff`] proves two programs cut the same
//! geometry, and [`planner`] estimates their cycle time as a controller would run them.

pub mod diff;
pub mod feeds;
pub mod fit;
pub mod fwords;
pub mod planner;
pub mod profile;
pub mod split;

pub use diff::{DiffError, DiffSettings, Matching, compare_geometry};
pub use feeds::{FeedChange, RepostError, rewrite_feeds};
pub use fwords::{FeedWordEdit, PostError, scale_feed_words, set_feed_words};
pub use planner::{Plan, PlanError, PlannerSettings, plan};
pub use profile::{
    BlockExtent, FeedProfile, ProfileError, ProfileSettings, RepostOptions, Reposted,
    feeds_for_extents, feeds_from_profile, pass_extents, repost_analyzed, repost_pass,
    repost_pass_trajectory,
};
pub use split::{SplitError, SplitProgram, SplitSettings, split_pass_blocks};
