//! Fuzzes the Xyz parser: any bytes must give a geometry or an error, never a panic, a hang
//! or a huge allocation.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use tosc::cloud::io::{Format, parse_geometry};

fuzz_target!(|data: &[u8]| {
    let _ = parse_geometry(
        Path::new("/nonexistent-tosc-fuzz/fuzz.xyz"),
        Format::Xyz,
        data,
    );
});
