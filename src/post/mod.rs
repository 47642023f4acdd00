//! Post: writing programs back. Only F words change; every other byte is kept.
//!
//! [`fwords`] is the low-level editor: it sets or scales F words in the program's own number
//! style and proves nothing else moved.

pub mod fwords;

pub use fwords::{FeedWordEdit, PostError, scale_feed_words, set_feed_words};

pub mod feeds;

pub use feeds::{FeedChange, RepostError, rewrite_feeds};
