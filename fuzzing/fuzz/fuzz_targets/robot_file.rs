#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| pushsense_fuzzing::robot_file(data));
