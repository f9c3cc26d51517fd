#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| pushsense_fuzzing::observer_table(data));
