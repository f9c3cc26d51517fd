//! `pushsense-fuzz-seeds DIR`: writes every harness's seeds ([`pushsense_fuzzing::seeds`]) to
//! `DIR/<target>/seed-NNN`, the starting corpus of `fuzzing/run.sh`.

use std::path::{Path, PathBuf};

fn main() {
    let Some(dir) = std::env::args_os().nth(1).map(PathBuf::from) else {
        eprintln!("usage: pushsense-fuzz-seeds DIR");
        std::process::exit(2);
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for (name, _) in pushsense_fuzzing::HARNESSES {
        let target = dir.join(name);
        let written = std::fs::create_dir_all(&target).and_then(|()| {
            let seeds = pushsense_fuzzing::seeds(name, &root);
            for (k, s) in seeds.iter().enumerate() {
                std::fs::write(target.join(format!("seed-{k:03}")), s)?;
            }
            Ok(seeds.len())
        });
        match written {
            Ok(n) => println!("{name}: {n} seeds in {}", target.display()),
            Err(e) => {
                eprintln!("{}: {e}", target.display());
                std::process::exit(1);
            }
        }
    }
}
