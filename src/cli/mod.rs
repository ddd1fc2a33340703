//! The `tosc` command line.
