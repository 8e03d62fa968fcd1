//! PROJECTION_CASES.md edge cases E1–E5 (Pathdreamer rules, with this crate's documented deviations for E3),
//! the real/imagined tiers, the structural map and bad input.

use std::error::Error;

use nalgebra::{Point3, Vector3};
use sali_projector::{
    Channel, ChannelData, FrameKind, History, PanoFrame, PanoPose, PanoSize, PixelLocator, PointCloud, ProjectorError,
    Splatter, Threads, splat,
};

type TestResult = Result<(), Box<dyn Error>>;

fn origin() -> Result<PanoPose, ProjectorError> {
    PanoPose::new(Point3::origin(), 0.0)
}

fn size256() -> Result<PanoSize, ProjectorError> {
    PanoSize::new(256)
}

/// Splats explicit target-frame points (target at the origin, heading 0) with both thread modes, checking
/// that they agree.
fn splat_points(points: &[[f64; 3]], classes: &[u8]) -> Result<sali_projector::Guidance, Box<dyn Error>> {
    let cloud = PointCloud::from_points(points.iter().map(|p| Point3::from(*p)).collect(), classes.to_vec())?;
    let locator = PixelLocator::new(size256()?);
    let g = splat(&[&cloud], &[], &origin()?, &locator, Threads::Single)?;
    assert_eq!(splat(&[&cloud], &[], &origin()?, &locator, Threads::Rayon)?, g);
    Ok(g)
}

fn valid_pixels(g: &sali_projector::Guidance) -> Vec<(usize, usize)> {
    let w = g.size().width();
    (0..g.size().pixels()).filter(|&i| g.valid()[i]).map(|i| (i % w, i / w)).collect()
}

#[test]
fn e1_invalid_depth_is_never_projected() -> TestResult {
    let size = PanoSize::new(4)?;
    let mut depth = vec![0.0f32; size.pixels()];
    let bad = [0.0, 10.0, 10.5, f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1.0, 9.999_999];
    depth[..bad.len()].copy_from_slice(&bad);
    depth[20] = 2.5;
    let mut semantic = vec![3u8; size.pixels()];
    semantic[21] = 0; // void class: dropped as Pathdreamer's semantic memory does
    depth[21] = 2.0;
    let frame = PanoFrame::new(size, origin()?, depth, semantic)?;
    let cloud = frame.unproject(Threads::Single);
    assert_eq!(cloud.len(), 2, "only the 9.999999 m and 2.5 m pixels are valid");
    let expected = size.point_in_pano(20 % 8, 20 / 8, 2.5).ok_or("valid depth")?;
    assert!((cloud.points_in_world()[1] - expected).norm() < 1e-12);
    Ok(())
}

#[test]
fn e2a_point_between_10_and_10_1_m_writes_class_but_depth_reads_1() -> TestResult {
    let g = splat_points(&[[0.0, 10.05, 0.0]], &[4])?;
    assert_eq!(valid_pixels(&g), vec![(256, 128)]);
    let i = 128 * 512 + 256;
    assert_eq!(g.semantic()[i], 4);
    assert_eq!(g.depth_m()[i], 10.0);
    assert_eq!(g.depth_normalised()[i], 1.0);
    Ok(())
}

#[test]
fn e2b_point_beyond_10_1_m_writes_nothing() -> TestResult {
    let g = splat_points(&[[0.0, 12.0, 0.0], [0.0, 10.1, 0.0]], &[4, 4])?;
    assert!(valid_pixels(&g).is_empty());
    assert!(g.semantic().iter().all(|&c| c == 0));
    Ok(())
}

#[test]
fn e3_seam_and_pole_points_wrap_instead_of_vanishing() -> TestResult {
    // Pathdreamer sends u* = W (exactly along −y) and v* = H (straight down) to its pixel-(0,0) bucket; here
    // they land where they belong: column 0 (heading π ≡ −π) and the bottom row.
    let g = splat_points(&[[0.0, -2.0, 0.0]], &[6])?;
    assert_eq!(valid_pixels(&g), vec![(0, 128)]);
    let g = splat_points(&[[0.0, 0.0, -2.0]], &[6])?;
    assert_eq!(valid_pixels(&g), vec![(384, 255)], "atan2(0, 0) = 0 gives Pathdreamer's column 3W/4");
    let g = splat_points(&[[0.0, 0.0, 2.0]], &[6])?;
    assert_eq!(valid_pixels(&g), vec![(384, 0)]);
    // The camera centre itself has no direction and is dropped.
    assert!(valid_pixels(&splat_points(&[[0.0, 0.0, 0.0]], &[6])?).is_empty());
    Ok(())
}

#[test]
fn e4_front_surface_tolerance_and_max_class() -> TestResult {
    let dir = Vector3::new(1.0, 0.0, -0.01).normalize();
    for (r1, c1, r2, c2, expect) in [(2.0, 3, 2.05, 9, 9), (2.0, 9, 2.3, 3, 9), (2.0, 3, 2.3, 9, 3)] {
        let (p1, p2) = (dir * r1, dir * r2);
        let g = splat_points(&[[p1.x, p1.y, p1.z], [p2.x, p2.y, p2.z]], &[c1, c2])?;
        assert_eq!(valid_pixels(&g), vec![(384, 128)]);
        let i = 128 * 512 + 384;
        assert!((g.depth_normalised()[i] - 0.2).abs() < 1e-7);
        assert_eq!(g.semantic()[i], expect, "{r1} m class {c1} vs {r2} m class {c2}");
    }
    Ok(())
}

/// The band test runs in f32, as in Pathdreamer's float32 z-buffer: with zmin = 2 m the threshold is
/// 2f32 + 0.1f32 = 2.0999999046 m. A point at 2.09999996 m rounds to exactly that, so it is outside the band
/// (an f64 test would let it in); one at 2.0999997 m rounds to 2.0999996662 m and is inside.
#[test]
fn e4_band_edge_is_decided_in_f32() -> TestResult {
    let dir = Vector3::new(1.0, 0.0, -0.01).normalize();
    for (r2, expect) in [(2.099_999_96, 3), (2.099_999_7, 9)] {
        let (p1, p2) = (dir * 2.0, dir * r2);
        let g = splat_points(&[[p1.x, p1.y, p1.z], [p2.x, p2.y, p2.z]], &[3, 9])?;
        assert_eq!(g.semantic()[128 * 512 + 384], expect, "second point at {r2} m");
    }
    Ok(())
}

#[test]
fn e4_rgb_follows_the_winning_point() -> TestResult {
    // Same class within 0.1 m: the nearer point wins and brings its colour (not a per-channel max).
    let dir = Vector3::new(1.0, 0.0, -0.01).normalize();
    let points = vec![Point3::from(dir * 2.05), Point3::from(dir * 2.0)];
    let cloud = PointCloud::from_points(points, vec![9, 9])?.with_channel(Channel::rgb(vec![255, 0, 0, 0, 0, 255]))?;
    let g = splat(&[&cloud], &[], &origin()?, &PixelLocator::new(size256()?), Threads::Single)?;
    let i = 128 * 512 + 384;
    assert_eq!(&g.rgb().ok_or("rgb channel")?[3 * i..3 * i + 3], &[0, 0, 255]);
    Ok(())
}

#[test]
fn e5_empty_pixels_are_masked() -> TestResult {
    let cloud = PointCloud::from_points(vec![Point3::new(1.0, 1.0, 0.0)], vec![2])?
        .with_channel(Channel::rgb(vec![10, 20, 30]))?;
    let g = splat(&[&cloud], &[], &origin()?, &PixelLocator::new(size256()?), Threads::Single)?;
    let empty = 0; // pixel (0, 0): no Pathdreamer garbage bucket
    assert!(!g.valid()[empty]);
    assert_eq!((g.semantic()[empty], g.depth_m()[empty], g.depth_normalised()[empty]), (0, 0.0, 1.0));
    assert_eq!(&g.rgb().ok_or("rgb")?[0..3], &[0, 0, 0]);
    assert_eq!(g.valid().iter().filter(|&&v| v).count(), 1);
    Ok(())
}

#[test]
fn imagined_points_only_fill_pixels_without_real_points() -> TestResult {
    let dir_a = Vector3::new(1.0, 0.0, -0.01).normalize();
    let dir_b = Vector3::new(0.0, 1.0, -0.01).normalize();
    let real = PointCloud::from_points(vec![Point3::from(dir_a * 3.0)], vec![2])?;
    // Nearer and of a larger class, but imagined: it must not replace the real point in pixel A.
    let imagined = PointCloud::from_points(vec![Point3::from(dir_a * 1.0), Point3::from(dir_b * 2.0)], vec![30, 31])?;
    let mut history = History::new(2);
    history.push(FrameKind::Real, real)?;
    history.push(FrameKind::Imagined, imagined)?;
    let g = history.render(&origin()?, &mut Splatter::new(size256()?), Threads::Single)?;
    let (a, b) = (128 * 512 + 384, 128 * 512 + 256);
    assert_eq!((g.semantic()[a], g.imagined()[a]), (2, false));
    assert!((g.depth_m()[a] - 3.0).abs() < 1e-6);
    assert_eq!((g.semantic()[b], g.imagined()[b]), (31, true));
    assert_eq!(g.valid().iter().filter(|&&v| v).count(), 2);
    Ok(())
}

#[test]
fn history_keeps_the_last_k_frames() -> TestResult {
    let mut history = History::new(2);
    for k in 1..=3u8 {
        history.push(FrameKind::Real, PointCloud::from_points(vec![Point3::new(1.0, f64::from(k), 0.0)], vec![k])?)?;
    }
    assert_eq!(history.len(), 2);
    let g = history.render(&origin()?, &mut Splatter::new(size256()?), Threads::Single)?;
    let classes: Vec<u8> = g.semantic().iter().copied().filter(|&c| c != 0).collect();
    assert_eq!(classes.len(), 2);
    assert!(!classes.contains(&1), "the oldest frame was evicted");
    Ok(())
}

#[test]
fn structural_map_is_one_hot_plus_depth() -> TestResult {
    let g = splat_points(&[[2.0, 0.0, 0.0]], &[5])?;
    let n = g.size().pixels();
    let map = g.structural_map(42)?;
    assert_eq!(map.len(), 43 * n);
    let i = 128 * 512 + 384;
    assert_eq!(map[5 * n + i], 1.0);
    assert_eq!((0..42).map(|c| map[c * n + i]).sum::<f32>(), 1.0);
    assert!((map[42 * n + i] - 0.2).abs() < 1e-7);
    assert_eq!((map[0], map[42 * n]), (1.0, 1.0), "empty: void one-hot, depth 1.0");
    match g.structural_map(5) {
        Err(ProjectorError::ClassOutOfRange { class: 5, u: 384, v: 128, num_classes: 5 }) => Ok(()),
        other => Err(format!("expected ClassOutOfRange, got {other:?}").into()),
    }
}

#[test]
fn bad_input_gives_typed_errors() -> TestResult {
    let size = PanoSize::new(4)?;
    let pose = origin()?;
    assert!(matches!(
        PanoFrame::new(size, pose, vec![1.0; 31], vec![1; 32]),
        Err(ProjectorError::LengthMismatch { expected: 32, found: 31, .. })
    ));
    assert!(matches!(
        PanoFrame::new(size, pose, vec![1.0; 32], vec![1; 33]),
        Err(ProjectorError::LengthMismatch { expected: 32, found: 33, .. })
    ));
    let frame = PanoFrame::new(size, pose, vec![1.0; 32], vec![1; 32])?;
    assert!(matches!(
        frame.clone().with_channel(Channel::rgb(vec![0; 95])),
        Err(ProjectorError::LengthMismatch { expected: 96, found: 95, .. })
    ));
    assert!(matches!(
        frame.with_channel(Channel::rgb(vec![0; 96]))?.with_channel(Channel::rgb(vec![0; 96])),
        Err(ProjectorError::DuplicateChannel { .. })
    ));
    assert!(matches!(PanoPose::new(Point3::new(f64::NAN, 0.0, 0.0), 0.0), Err(ProjectorError::NonFinitePose { .. })));
    assert!(matches!(PanoPose::new(Point3::origin(), f64::INFINITY), Err(ProjectorError::NonFinitePose { .. })));
    assert!(matches!(
        PointCloud::from_points(vec![Point3::origin(), Point3::new(0.0, f64::NAN, 0.0)], vec![1, 1]),
        Err(ProjectorError::NonFinitePoint { index: 1 })
    ));
    assert!(matches!(
        PointCloud::from_points(vec![Point3::origin()], vec![]),
        Err(ProjectorError::LengthMismatch { .. })
    ));
    let plain = PointCloud::from_points(vec![Point3::new(1.0, 0.0, 0.0)], vec![1])?;
    let coloured = plain.clone().with_channel(Channel::new("feat", 2, ChannelData::F32(vec![0.5, 0.25])))?;
    let locator = PixelLocator::new(size);
    assert!(matches!(
        splat(&[&plain], &[&coloured], &pose, &locator, Threads::Single),
        Err(ProjectorError::ChannelMismatch { .. })
    ));
    let mut history = History::new(3);
    history.push(FrameKind::Real, plain)?;
    assert!(matches!(history.push(FrameKind::Imagined, coloured), Err(ProjectorError::ChannelMismatch { .. })));
    Ok(())
}

#[test]
fn extra_channels_are_carried() -> TestResult {
    let cloud = PointCloud::from_points(vec![Point3::new(2.0, 0.0, 0.0)], vec![4])?.with_channel(Channel::new(
        "feat",
        2,
        ChannelData::F32(vec![0.5, 0.25]),
    ))?;
    let g = splat(&[&cloud], &[], &origin()?, &PixelLocator::new(size256()?), Threads::Rayon)?;
    let i = 128 * 512 + 384;
    match g.channel("feat").map(|c| &c.data) {
        Some(ChannelData::F32(d)) => {
            assert_eq!((d.len(), d[2 * i], d[2 * i + 1], d[0]), (2 * 512 * 256, 0.5, 0.25, 0.0))
        }
        other => return Err(format!("feat channel missing: {other:?}").into()),
    }
    Ok(())
}

#[test]
fn reused_buffers_give_the_same_bundle_as_fresh_ones() -> TestResult {
    // A big busy scene, then a sparse one with other channels and an imagined tier, through one Splatter:
    // nothing of the first call may leak into the second.
    let size = PanoSize::new(48)?;
    let room = crate::common::furnished_room();
    let seen = room.render(size, PanoPose::new(Point3::new(0.0, 0.0, 1.5), 0.3)?)?;
    let target = PanoPose::new(Point3::new(0.5, 1.0, 1.4), -1.0)?;
    let mut splatter = Splatter::new(size);
    for threads in [Threads::Single, Threads::Rayon] {
        let mut out = splatter.splat(&[&seen.unproject(threads)], &[], &target, threads)?;
        let sparse = PointCloud::from_points(vec![Point3::new(1.5, 1.0, 1.4)], vec![3])?.with_channel(Channel::new(
            "feat",
            1,
            ChannelData::F32(vec![0.5]),
        ))?;
        let sparse_imagined = PointCloud::from_points(vec![Point3::new(0.5, -1.0, 1.4)], vec![4])?
            .with_channel(Channel::new("feat", 1, ChannelData::F32(vec![0.25])))?;
        splatter.splat_into(&[&sparse], &[&sparse_imagined], &target, threads, &mut out)?;
        let fresh = splat(&[&sparse], &[&sparse_imagined], &target, &PixelLocator::new(size), threads)?;
        assert_eq!(out, fresh, "{threads:?}");
        assert_eq!(out.valid().iter().filter(|&&v| v).count(), 2);
    }
    // Evicting the oldest frame: the same result as a history that only ever held the last two.
    let poses = [(0.0, 0.0, 0.0), (1.0, 0.5, 1.2), (-1.0, 1.0, -2.0)];
    let frames: Vec<PanoFrame> = poses
        .iter()
        .map(|&(x, y, h)| room.render(size, PanoPose::new(Point3::new(x, y, 1.5), h)?))
        .collect::<Result<_, _>>()?;
    let mut reused = History::new(2);
    let mut fresh = History::new(2);
    for f in &frames {
        reused.push_frame(FrameKind::Real, f.clone())?;
    }
    for f in &frames[1..] {
        fresh.push(FrameKind::Real, f.unproject(Threads::Single))?;
    }
    assert_eq!(
        reused.render(&target, &mut splatter, Threads::Single)?,
        fresh.render(&target, &mut Splatter::new(size), Threads::Single)?
    );
    Ok(())
}
