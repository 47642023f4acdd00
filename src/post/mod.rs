//! Post: writing programs back. Only F words change; every other byte is kept.
