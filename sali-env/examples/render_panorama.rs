//! Render one viewpoint of a world directory to PNG files (RGB, 16-bit depth, semantics, instances):
//! `cargo run -p sali-env --release --example render_panorama -- WORLD_DIR OUT_DIR [HEIGHT]`.

use std::path::PathBuf;

use anyhow::Context;
use sali_env::{ObservationSource, PanoramaConfig, RenderSource, ViewConfig, write_panorama_pngs};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let world = PathBuf::from(args.next().context("usage: render_panorama WORLD_DIR OUT_DIR [HEIGHT]")?);
    let out = PathBuf::from(args.next().context("usage: render_panorama WORLD_DIR OUT_DIR [HEIGHT]")?);
    let height: usize = args.next().map(|h| h.parse()).transpose()?.unwrap_or(256);
    let scans = std::fs::read_to_string(world.join("connectivity/scans.txt"))?;
    let scan = scans.lines().next().context("no scans")?.to_owned();
    let records =
        sali_eval::connectivity::read_records(&world.join("connectivity").join(format!("{scan}_connectivity.json")))?;
    let source = RenderSource::from_world_dir(
        &world,
        std::slice::from_ref(&scan),
        PanoramaConfig { height },
        ViewConfig::default(),
    )?;
    let viewpoint = &records[records.len() / 2].image_id;
    let panorama = source.panorama(&scan, viewpoint)?;
    write_panorama_pngs(&panorama, &out, &scan, viewpoint)?;
    println!("wrote {}/{scan}/{viewpoint}_{{rgb,depth,semantic,instance}}.png", out.display());
    Ok(())
}
