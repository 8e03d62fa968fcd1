//! A panorama PNG through sali-env's disk source reader, as the RGB, depth, semantic or instance image of a frame
//! whose other images are valid (the first byte picks which).
#![no_main]
use std::path::Path;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use sali_env::panorama_from_png_bytes;

/// Valid 8 x 4 RGB, depth, semantic and instance PNGs.
fn valid() -> &'static [Vec<u8>; 4] {
    static VALID: OnceLock<[Vec<u8>; 4]> = OnceLock::new();
    VALID.get_or_init(|| {
        let frame = sali_env::Frame {
            height: 4,
            width: 8,
            rgb: vec![7; 96],
            depth: vec![1.5; 32],
            semantic: vec![2; 32],
            instance: vec![3; 32],
        };
        let dir = std::env::temp_dir().join(format!("sali-fuzz-pano-{}", std::process::id()));
        sali_env::write_panorama_pngs(&frame, &dir, "s", "v").expect("writes");
        let read = |kind: &str| std::fs::read(dir.join("s").join(format!("v_{kind}.png"))).expect("reads");
        [read("rgb"), read("depth"), read("semantic"), read("instance")]
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, png)) = data.split_first() else { return };
    let mut images: Vec<&[u8]> = valid().iter().map(Vec::as_slice).collect();
    images[usize::from(pick % 4)] = png;
    let p = Path::new("fuzz.png");
    let _ = panorama_from_png_bytes((p, images[0]), (p, images[1]), (p, images[2]), Some((p, images[3])));
});
