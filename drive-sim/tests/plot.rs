//! `drive-sim plot` writes a valid PNG of one run, with the traces drawn in every panel.

use std::path::Path;
use std::process::Command;
use std::sync::atomic::AtomicBool;

use drive_sim::dataset::{self, GenerateOptions};
use drive_sim::{Scenario, plot};
use pushsense_shared::dataset::Dataset;

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// Checks the PNG signature, that every chunk's CRC is right, that IHDR comes first with
/// the expected size and IEND last; returns the chunk types.
fn check_png(bytes: &[u8], width: u32, height: u32) -> Vec<String> {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    let mut at = 8;
    let mut types = Vec::new();
    while at < bytes.len() {
        let len = u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
        let body = &bytes[at + 4..at + 8 + len];
        let crc = u32::from_be_bytes(bytes[at + 8 + len..at + 12 + len].try_into().unwrap());
        assert_eq!(crc32(body), crc, "CRC of chunk {}", types.len());
        types.push(String::from_utf8_lossy(&body[..4]).into_owned());
        if types.len() == 1 {
            assert_eq!(&body[..4], b"IHDR");
            assert_eq!(u32::from_be_bytes(body[4..8].try_into().unwrap()), width);
            assert_eq!(u32::from_be_bytes(body[8..12].try_into().unwrap()), height);
        }
        at += 12 + len;
    }
    assert_eq!(at, bytes.len(), "trailing bytes");
    assert_eq!(types.last().map(String::as_str), Some("IEND"));
    assert!(types.iter().any(|t| t == "IDAT"));
    types
}

#[test]
fn plot_writes_a_valid_png_with_every_trace() {
    let dir = std::env::temp_dir().join(format!("drive-sim-plot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let text = Scenario::case(3)
        .unwrap()
        .text
        .replace("fidelity = \"switching\"", "fidelity = \"averaged\"");
    let scenario = Scenario::parse(&text, Path::new("case3-averaged.toml")).unwrap();
    let ds = dir.join("ds");
    dataset::generate(
        &GenerateOptions {
            scenario: &scenario,
            runs: 2,
            jobs: 1,
            out: &ds,
        },
        &AtomicBool::new(false),
        &|| {},
    )
    .unwrap();

    let png = dir.join("run1.png");
    let o = Command::new(env!("CARGO_BIN_EXE_drive-sim"))
        .args([
            "plot",
            ds.to_str().unwrap(),
            "--run",
            "1",
            "--out",
            png.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    check_png(&std::fs::read(&png).unwrap(), plot::SIZE.0, plot::SIZE.1);

    // Every one of the four stacked panels has blue trace pixels; the torque panel has the
    // red push overlay.
    let d = Dataset::open(&ds).unwrap();
    let (w, h) = (plot::SIZE.0 as usize, plot::SIZE.1 as usize);
    let mut rgb = vec![0u8; w * h * 3];
    plot::render(&d, 1, &mut rgb).unwrap();
    let pixel = |x: usize, y: usize| {
        let i = (y * w + x) * 3;
        (rgb[i], rgb[i + 1], rgb[i + 2])
    };
    for panel in 0..4 {
        let rows = panel * h / 4..(panel + 1) * h / 4;
        let blue = rows
            .clone()
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| pixel(x, y) == (0, 0, 255))
            .count();
        assert!(blue > 500, "panel {panel}: {blue} blue pixels");
        if panel == 3 {
            let red = rows
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .filter(|&(x, y)| pixel(x, y) == (255, 0, 0))
                .count();
            assert!(red > 500, "push overlay: {red} red pixels");
        }
    }
    // A run that does not exist is refused and writes nothing.
    let missing = dir.join("missing.png");
    let o = Command::new(env!("CARGO_BIN_EXE_drive-sim"))
        .args([
            "plot",
            ds.to_str().unwrap(),
            "--run",
            "9",
            "--out",
            missing.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("run 9 does not exist"));
    assert!(!missing.exists());
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
