#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| pamrc_fuzz::npy_input(data));
