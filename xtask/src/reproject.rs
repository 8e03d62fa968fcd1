//! `cargo xtask reproject`: move a panorama from the pose it was taken at to another pose and write the
//! guidance PNGs (what SALI's imagination models are conditioned on).
//!
//! Example (a Matterport skybox-stitched depth pano, world-aligned, moved 1 m along +y):
//! `cargo xtask reproject --depth pano_depth.png --semantic pano_sem.png --rgb pano.png \
//!  --src-pos 0,0,1.5 --tgt-pos 0,1,1.5 --out runs/reproject`

use std::path::PathBuf;

use anyhow::Context;
use nalgebra::Point3;
use sali_projector::io::{FramePaths, read_frame, write_guidance};
use sali_projector::{FrameKind, History, PanoPose, PanoSize, Splatter, Threads};

/// Flags of `cargo xtask reproject`.
#[derive(Debug, clap::Args)]
pub struct ReprojectArgs {
    /// 16-bit depth PNG of the source panorama (H × 2H, Euclidean range in Matterport's 0.25 mm units).
    #[arg(long)]
    pub depth: PathBuf,
    /// 8-bit semantic PNG (mpcat40 ids); without it every valid pixel is projected as class 1 (wall).
    #[arg(long)]
    pub semantic: Option<PathBuf>,
    /// 8-bit RGB PNG; the guidance then has an rgb.png.
    #[arg(long)]
    pub rgb: Option<PathBuf>,
    /// Source camera position `x,y,z` in metres (Matterport world frame, z up).
    #[arg(long, value_parser = parse_xyz, allow_hyphen_values = true)]
    pub src_pos: [f64; 3],
    /// Matterport heading in degrees (clockwise from +y) that the source pano's centre column looks at; 0 is a
    /// world-aligned pano as Pathdreamer uses.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub src_heading_deg: f64,
    /// Target camera position `x,y,z` in metres.
    #[arg(long, value_parser = parse_xyz, allow_hyphen_values = true)]
    pub tgt_pos: [f64; 3],
    /// Heading in degrees the target pano's centre column should look at.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub tgt_heading_deg: f64,
    /// Target panorama height H (width 2H); default: the source's.
    #[arg(long)]
    pub height: Option<usize>,
    /// Output folder for rgb.png, depth.png (16-bit, 0.25 mm), semantic.png and mask.png (255 = projected).
    #[arg(long, default_value = "runs/reproject")]
    pub out: PathBuf,
}

fn parse_xyz(text: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [x, y, z] = parts.as_slice() else {
        return Err(format!("expected x,y,z (three comma-separated numbers), got {text:?}"));
    };
    let num = |s: &str| s.parse::<f64>().map_err(|e| format!("{s:?} in {text:?}: {e}"));
    Ok([num(x)?, num(y)?, num(z)?])
}

/// Runs the task.
pub fn run(args: ReprojectArgs) -> anyhow::Result<()> {
    let [x, y, z] = args.src_pos;
    let src = PanoPose::new(Point3::new(x, y, z), args.src_heading_deg.to_radians()).context("source pose")?;
    let [x, y, z] = args.tgt_pos;
    let tgt = PanoPose::new(Point3::new(x, y, z), args.tgt_heading_deg.to_radians()).context("target pose")?;
    let paths = FramePaths { depth: args.depth.clone(), semantic: args.semantic.clone(), rgb: args.rgb.clone() };
    let frame =
        read_frame(&paths, src).with_context(|| format!("reading the source frame {}", args.depth.display()))?;
    let size = match args.height {
        Some(h) => PanoSize::new(h).context("--height")?,
        None => frame.size(),
    };
    let source_size = frame.size();
    let mut history = History::new(1);
    history.push_frame(FrameKind::Real, frame)?;
    let guidance = history.render(&tgt, &mut Splatter::new(size), Threads::default())?;
    let written = write_guidance(&args.out, &guidance)
        .with_context(|| format!("writing the guidance to {}", args.out.display()))?;
    let valid = guidance.valid().iter().filter(|&&v| v).count();
    println!(
        "reprojected {}×{} → {}×{}: {valid} of {} target pixels filled ({:.1} %)",
        source_size.height(),
        source_size.width(),
        size.height(),
        size.width(),
        size.pixels(),
        100.0 * valid as f64 / size.pixels() as f64
    );
    for path in written {
        println!("wrote {}", path.display());
    }
    Ok(())
}
