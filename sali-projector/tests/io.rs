//! PNG readers and writers: round trips in Matterport's formats and clear errors for wrong files.

use std::error::Error;

use image::{ImageBuffer, Luma, Rgb};
use nalgebra::Point3;
use sali_projector::io::{
    FramePaths, read_depth_png, read_frame, read_rgb_png, read_semantic_png, write_depth_png, write_guidance,
    write_rgb_png, write_semantic_png,
};
use sali_projector::{FrameKind, History, PanoPose, PanoSize, ProjectorError, Splatter, Threads};

use crate::common;

type TestResult = Result<(), Box<dyn Error>>;

#[test]
fn depth_png_round_trip_in_quarter_millimetres() -> TestResult {
    let dir = tempfile::tempdir()?;
    let size = PanoSize::new(2)?;
    let depth = [1.23456f32, 0.0, 9.99, 10.0, f32::NAN, -2.0, 0.00012, 3.0];
    let path = dir.path().join("d.png");
    write_depth_png(&path, size, &depth)?;
    let back = read_depth_png(&path)?;
    assert_eq!(back.size, size);
    let expect = [1.2345f32, 0.0, 9.99, 0.0, 0.0, 0.0, 0.0, 3.0];
    for (i, (b, e)) in back.data.iter().zip(expect).enumerate() {
        assert!((b - e).abs() <= 0.000_125 + 1e-6, "pixel {i}: {b} vs {e}");
    }
    // The raw value is metres × 4000.
    let raw = image::open(&path)?.into_luma16();
    assert_eq!(raw.get_pixel(0, 0).0[0], 4938);
    Ok(())
}

#[test]
fn rgb_and_semantic_round_trip() -> TestResult {
    let dir = tempfile::tempdir()?;
    let size = PanoSize::new(3)?;
    let rgb: Vec<u8> = (0..54).map(|i| (i * 7) as u8).collect();
    let sem: Vec<u8> = (0..18).map(|i| i as u8).collect();
    write_rgb_png(dir.path().join("rgb.png"), size, &rgb)?;
    write_semantic_png(dir.path().join("sem.png"), size, &sem)?;
    assert_eq!(read_rgb_png(dir.path().join("rgb.png"))?.data, rgb);
    assert_eq!(read_semantic_png(dir.path().join("sem.png"))?.data, sem);
    assert!(matches!(
        write_rgb_png(dir.path().join("x.png"), size, &rgb[1..]),
        Err(ProjectorError::LengthMismatch { .. })
    ));
    Ok(())
}

#[test]
fn wrong_files_give_typed_errors_naming_the_file() -> TestResult {
    let dir = tempfile::tempdir()?;
    let eight_bit = dir.path().join("eight.png");
    ImageBuffer::<Luma<u8>, _>::from_raw(4, 2, vec![1u8; 8]).ok_or("buffer")?.save(&eight_bit)?;
    match read_depth_png(&eight_bit) {
        Err(e @ ProjectorError::PixelFormat { .. }) => assert!(e.to_string().contains("eight.png"), "{e}"),
        other => return Err(format!("8-bit depth accepted: {other:?}").into()),
    }
    let square = dir.path().join("square.png");
    ImageBuffer::<Rgb<u8>, _>::from_raw(4, 4, vec![1u8; 48]).ok_or("buffer")?.save(&square)?;
    assert!(matches!(read_rgb_png(&square), Err(ProjectorError::NotEquirectangular { width: 4, height: 4, .. })));
    assert!(matches!(read_semantic_png(dir.path().join("missing.png")), Err(ProjectorError::Io { .. })));
    let garbage = dir.path().join("garbage.png");
    std::fs::write(&garbage, b"not a png")?;
    assert!(matches!(read_depth_png(&garbage), Err(ProjectorError::Image { .. })));
    // A frame whose semantics are a different size than its depth.
    let depth = dir.path().join("depth.png");
    write_depth_png(&depth, PanoSize::new(2)?, &[1.0; 8])?;
    write_semantic_png(dir.path().join("sem.png"), PanoSize::new(3)?, &[1; 18])?;
    let paths = FramePaths { depth, semantic: Some(dir.path().join("sem.png")), rgb: None };
    assert!(matches!(
        read_frame(&paths, PanoPose::new(Point3::origin(), 0.0)?),
        Err(ProjectorError::SizeMismatch { .. })
    ));
    Ok(())
}

#[test]
fn frame_on_disk_to_guidance_on_disk() -> TestResult {
    let dir = tempfile::tempdir()?;
    let size = PanoSize::new(32)?;
    let pose = PanoPose::new(Point3::new(0.0, 0.0, 1.5), 0.4)?;
    let rendered = common::furnished_room().render(size, pose)?;
    write_depth_png(dir.path().join("depth.png"), size, rendered.depth_m())?;
    write_semantic_png(dir.path().join("semantic.png"), size, rendered.semantic())?;
    let rgb = match &rendered.channels()[0].data {
        sali_projector::ChannelData::U8(d) => d.clone(),
        _ => return Err("rgb channel".into()),
    };
    write_rgb_png(dir.path().join("rgb.png"), size, &rgb)?;
    let paths = FramePaths {
        depth: dir.path().join("depth.png"),
        semantic: Some(dir.path().join("semantic.png")),
        rgb: Some(dir.path().join("rgb.png")),
    };
    let frame = read_frame(&paths, pose)?;
    let mut history = History::new(1);
    history.push_frame(FrameKind::Real, frame)?;
    let guidance = history.render(&pose, &mut Splatter::new(size), Threads::Single)?;
    let out = dir.path().join("out");
    let written = write_guidance(&out, &guidance)?;
    assert_eq!(written.len(), 4);
    // Same pose: the guidance reproduces the frame (depth to the file's 0.25 mm quantisation).
    assert_eq!(read_rgb_png(out.join("rgb.png"))?.data, rgb);
    assert_eq!(read_semantic_png(out.join("semantic.png"))?.data, rendered.semantic());
    let depth_back = read_depth_png(out.join("depth.png"))?.data;
    for (a, b) in depth_back.iter().zip(rendered.depth_m()) {
        assert!((a - b).abs() <= 0.000_126, "{a} vs {b}");
    }
    Ok(())
}

/// A PNG that is only a header claiming `width` x `height` 8-bit RGB pixels (valid CRCs, no image data).
pub fn forged_png_header(width: u32, height: u32) -> Vec<u8> {
    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
            }
        }
        !crc
    }
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8], data: &[u8]| {
        png.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend_from_slice(data);
        png.extend_from_slice(&body);
        png.extend_from_slice(&crc32(&body).to_be_bytes());
    };
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    // The decoder reads the header up to the first data chunk: a few bytes of (not even valid) zlib.
    chunk(b"IDAT", &[0x78, 0x9c, 0, 0]);
    chunk(b"IEND", &[]);
    png
}

#[test]
fn a_png_claiming_more_pixels_than_its_bytes_hold_is_refused_before_decoding() -> TestResult {
    let png = forged_png_header(200_000, 100_000);
    let err = sali_projector::io::decode_rgb_png(std::path::Path::new("forged.png"), &png).expect_err("forged");
    assert!(matches!(err, ProjectorError::ImplausibleImage { width: 200_000, height: 100_000, .. }), "{err}");
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("forged.png");
    std::fs::write(&path, &png)?;
    assert!(matches!(read_depth_png(&path), Err(ProjectorError::ImplausibleImage { .. })));
    // A small header passes the check and fails on the missing data instead.
    let err = sali_projector::io::decode_rgb_png(std::path::Path::new("small.png"), &forged_png_header(4, 2));
    assert!(matches!(err, Err(ProjectorError::Image { .. })), "{err:?}");
    Ok(())
}
