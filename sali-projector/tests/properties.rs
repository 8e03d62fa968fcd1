//! Property tests with fixed ChaCha seeds (reproducible; failures shrink and are reported with their inputs).

use std::f64::consts::PI;

use nalgebra::{Point3, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, RngSeed};
use sali_projector::{
    ChannelData, Guidance, PanoFrame, PanoPose, PanoSize, PixelLocator, PointCloud, Threads, is_valid_range, splat,
};

use crate::common;

fn config(seed: u64, cases: u32) -> Config {
    Config {
        cases,
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        ..Config::default()
    }
}

/// A free camera position in [`common::furnished_room`] at a plausible height.
fn free_position() -> impl Strategy<Value = Point3<f64>> {
    (-2.7f64..2.7, -1.7f64..2.7, 0.3f64..2.5)
        .prop_map(|(x, y, z)| Point3::new(x, y, z))
        .prop_filter("camera inside an obstacle", |p| common::furnished_room().is_free(p))
}

fn channel_u8<'a>(g: &'a Guidance, name: &str) -> &'a [u8] {
    match g.channel(name).map(|c| &c.data) {
        Some(ChannelData::U8(d)) => d,
        _ => &[],
    }
}

fn channel_u32<'a>(g: &'a Guidance, name: &str) -> &'a [u32] {
    match g.channel(name).map(|c| &c.data) {
        Some(ChannelData::U32(d)) => d,
        _ => &[],
    }
}

proptest! {
    #![proptest_config(config(0x5a11_0001, 24))]

    /// unproject → splat into the same pose reproduces every valid pixel's depth, class and channels, for any
    /// heading; the rayon path gives the identical bundle.
    #[test]
    fn same_pose_round_trip(position in free_position(), heading in -PI..PI, height in prop::sample::select(vec![16usize, 24, 40])) {
        let size = PanoSize::new(height)?;
        let pose = PanoPose::new(position, heading)?;
        let frame = common::furnished_room().render(size, pose)?;
        let cloud = frame.unproject(Threads::Single);
        let g = splat(&[&cloud], &[], &pose, &PixelLocator::new(size), Threads::Single)?;
        let rgb_in = match &frame.channels()[0].data { ChannelData::U8(d) => d.clone(), _ => Vec::new() };
        let inst_in = match &frame.channels()[1].data { ChannelData::U32(d) => d.clone(), _ => Vec::new() };
        let mut valid_pixels = 0;
        for i in 0..size.pixels() {
            let d = frame.depth_m()[i];
            let expect_valid = is_valid_range(f64::from(d)) && frame.semantic()[i] != 0;
            prop_assert_eq!(g.valid()[i], expect_valid, "pixel {}", i);
            if !expect_valid { continue; }
            valid_pixels += 1;
            prop_assert!((g.depth_m()[i] - d).abs() <= 1e-5, "pixel {} depth {} vs {}", i, g.depth_m()[i], d);
            prop_assert_eq!(g.semantic()[i], frame.semantic()[i]);
            prop_assert_eq!(&channel_u8(&g, "rgb")[3 * i..3 * i + 3], &rgb_in[3 * i..3 * i + 3]);
            prop_assert_eq!(channel_u32(&g, "instance")[i], inst_in[i]);
        }
        prop_assert!(valid_pixels > size.pixels() / 2);
        let cloud_par = frame.unproject(Threads::Rayon);
        prop_assert_eq!(&cloud_par, &cloud);
        let g_par = splat(&[&cloud_par], &[], &pose, &PixelLocator::new(size), Threads::Rayon)?;
        prop_assert_eq!(g_par, g);
    }

    /// A source pano rotated by ψ_s (its pixels rolled, its heading set) and a target rotated by ψ_t give the
    /// world-aligned guidance rolled by ψ_t·W/2π columns.
    #[test]
    fn heading_is_a_column_roll(src in free_position(), tgt in free_position(), ks in 0usize..64, kt in 0usize..64) {
        let size = PanoSize::new(32)?;
        let w = size.width();
        let step = 2.0 * PI / w as f64;
        let aligned = common::furnished_room().render(size, PanoPose::new(src, 0.0)?)?;
        let roll = |buf: &[f32]| -> Vec<f32> {
            (0..size.pixels()).map(|i| buf[(i / w) * w + (i % w + ks) % w]).collect()
        };
        let roll_u8 = |buf: &[u8]| -> Vec<u8> {
            (0..size.pixels()).map(|i| buf[(i / w) * w + (i % w + ks) % w]).collect()
        };
        let rotated = PanoFrame::new(size, PanoPose::new(src, ks as f64 * step)?,
            roll(aligned.depth_m()), roll_u8(aligned.semantic()))?;
        let locator = PixelLocator::new(size);
        let g0 = splat(&[&aligned.unproject(Threads::Single)], &[], &PanoPose::new(tgt, 0.0)?, &locator, Threads::Single)?;
        let gt = splat(&[&rotated.unproject(Threads::Single)], &[], &PanoPose::new(tgt, kt as f64 * step)?, &locator, Threads::Rayon)?;
        for i in 0..size.pixels() {
            let j = (i / w) * w + (i % w + kt) % w;
            prop_assert_eq!(gt.valid()[i], g0.valid()[j], "pixel {} vs rolled {}", i, j);
            prop_assert_eq!(gt.semantic()[i], g0.semantic()[j]);
            prop_assert!((gt.depth_m()[i] - g0.depth_m()[j]).abs() <= 1e-5);
        }
    }

    /// Points behind a surface along the same ray lose the z-test even with a larger class id; the pixel keeps
    /// the nearest depth.
    #[test]
    fn points_behind_walls_lose(tgt in free_position(), pairs in prop::collection::vec(
        ((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 0.3f64..6.0, 0.1001f64..3.0, 1u8..40), 1..60)) {
        let size = PanoSize::new(64)?;
        let (mut points, mut classes, mut fronts) = (Vec::new(), Vec::new(), Vec::new());
        for ((x, y, z), near, gap, class) in &pairs {
            let Some(dir) = Vector3::new(*x, *y, *z).try_normalize(1e-3) else { continue };
            points.push(tgt + dir * *near);
            classes.push(*class);
            points.push(tgt + dir * (near + gap));
            classes.push(40);
            fronts.push((tgt + dir * *near, *near));
        }
        let cloud = PointCloud::from_points(points, classes)?;
        let target = PanoPose::new(tgt, 0.0)?;
        let locator = PixelLocator::new(size);
        let g = splat(&[&cloud], &[], &target, &locator, Threads::Single)?;
        for (p, near) in &fronts {
            let px = locator.locate(&(p - tgt.coords)).ok_or_else(|| TestCaseError::fail("not located"))?;
            let i = px.v * size.width() + px.u;
            prop_assert!(g.valid()[i]);
            prop_assert_ne!(g.semantic()[i], 40, "far point won pixel {}", i);
            prop_assert!(f64::from(g.depth_m()[i]) <= near + 1e-6);
        }
    }

    /// The fast locator equals truncating Pathdreamer's atan2/acos formula away from pixel borders.
    #[test]
    fn locator_matches_atan2_acos(x in -20.0f64..20.0, y in -20.0f64..20.0, z in -20.0f64..20.0, height in 2usize..700) {
        let size = PanoSize::new(height)?;
        let q = Point3::new(x, y, z);
        let Some(cont) = size.continuous_pixel(&q) else { return Ok(()) };
        let near_border = |c: f64| (c - c.round()).abs() < 1e-9;
        prop_assume!(!near_border(cont.u) && !near_border(cont.v));
        let px = PixelLocator::new(size).locate(&q).ok_or_else(|| TestCaseError::fail("not located"))?;
        prop_assert_eq!(px.u, (cont.u as usize) % size.width());
        prop_assert_eq!(px.v, (cont.v as usize).min(height - 1));
        prop_assert!((px.range_m - cont.range_m).abs() < 1e-12);
    }
}
