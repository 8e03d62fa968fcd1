#!/usr/bin/env python3
"""numpy peer for `benches/reproject.rs`: the same scene, the same K = 2 unproject + splat, vectorised.

The algorithm is Pathdreamer's (IMAGINE_SPEC.md section 2), written from the spec in the vectorised numpy form
a Python user would write: unproject every valid pixel, concatenate the history, project with arctan2 /
arccos, z-buffer with np.minimum.at, then the max class (and, as Pathdreamer, the per-channel max RGB) among
points within 0.1 m of the front with np.maximum.at. Single-threaded (numpy ufuncs are).

Run: python3 benches/numpy_peer.py [HEIGHT ...] [--repeats N]   (prints ms per iteration and ns per source pixel)
"""

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

DEPTH_SCALE = 10.0
Z_TOLERANCE = 0.1
# Scene of benches/reproject.rs: room (min, max) and blocks (min, max, class).
ROOM = (np.array([-3.0, -2.0, 0.0]), np.array([3.0, 3.0, 2.8]))
BLOCKS = [(np.array([1.0, 1.0, 0.0]), np.array([2.0, 2.2, 0.9]), 7),
          (np.array([-2.5, -1.5, 0.0]), np.array([-1.8, -0.2, 1.8]), 11)]
SOURCES = [(-1.0, -0.5, 1.5, 0.0), (0.8, 0.3, 1.5, 0.7)]
TARGET = (0.2, 1.2, 1.5, -0.4)


def rays_in_world(h, heading):
  w = 2 * h
  phi = 1.5 * np.pi - 2.0 * np.pi * (np.arange(w) + 0.5) / w
  eps = np.pi * (np.arange(h) + 0.5) / h
  phi = phi[None, :] - heading  # R_z(-heading) applied to the pano ray
  eps = eps[:, None]
  return np.stack([np.sin(eps) * np.cos(phi), np.sin(eps) * np.sin(phi),
                   np.broadcast_to(np.cos(eps), (h, w))], axis=-1)


def render(h, pose):
  """Depth (float32, m), class (uint8) and RGB of the box room, as sali_projector::BoxRoom::render."""
  o = np.array(pose[:3])
  d = rays_in_world(h, pose[3]).reshape(-1, 3)
  with np.errstate(divide="ignore", invalid="ignore"):
    t_exit = np.where(d > 0, (ROOM[1] - o) / d, np.where(d < 0, (ROOM[0] - o) / d, np.inf))
  axis = np.argmin(t_exit, axis=1)
  rng = t_exit[np.arange(len(d)), axis]
  cls = np.where(axis == 2, np.where(d[:, 2] < 0, 2, 17), 1).astype(np.uint8)
  inst = 2 * axis + (d[np.arange(len(d)), axis] > 0)
  for i, (bmin, bmax, bcls) in enumerate(BLOCKS):
    with np.errstate(divide="ignore", invalid="ignore"):
      t0, t1 = (bmin - o) / d, (bmax - o) / d
    near = np.nanmax(np.minimum(t0, t1), axis=1)
    far = np.nanmin(np.maximum(t0, t1), axis=1)
    hit = (near <= far) & (near > 0) & (near < rng)
    rng = np.where(hit, near, rng)
    cls = np.where(hit, bcls, cls).astype(np.uint8)
    inst = np.where(hit, 6 + i, inst)
  base = (40 + 25 * (inst % 8)).astype(np.uint8)
  rgb = np.stack([base, base // 2, 200 - base // 2], axis=-1).astype(np.uint8)
  return rng.astype(np.float32).reshape(h, 2 * h), cls.reshape(h, 2 * h), rgb.reshape(h, 2 * h, 3)


def unproject(depth, cls, rgb, pose):
  h, w = depth.shape
  r = depth.astype(np.float64)
  valid = (r > 0) & (r < DEPTH_SCALE) & (cls != 0)
  vv, uu = np.nonzero(valid)
  phi = 1.5 * np.pi - 2.0 * np.pi * (uu + 0.5) / w - pose[3]
  eps = np.pi * (vv + 0.5) / h
  rr = r[vv, uu]
  se = np.sin(eps)
  pts = np.stack([rr * se * np.cos(phi) + pose[0], rr * se * np.sin(phi) + pose[1],
                  rr * np.cos(eps) + pose[2]], axis=1)
  return pts, cls[vv, uu], rgb[vv, uu]


def splat(pts, cls, rgb, pose, h):
  w = 2 * h
  c, s = np.cos(pose[3]), np.sin(pose[3])
  dx, dy, dz = pts[:, 0] - pose[0], pts[:, 1] - pose[1], pts[:, 2] - pose[2]
  qx, qy = c * dx - s * dy, s * dx + c * dy
  rad = np.sqrt(qx * qx + qy * qy + dz * dz)
  hh = 1.5 * np.pi - np.arctan2(qy, qx)
  hh = np.where(hh <= 0, hh + 2 * np.pi, hh)
  hh = np.where(hh > 2 * np.pi, hh - 2 * np.pi, hh)
  with np.errstate(divide="ignore", invalid="ignore"):
    eps = np.arccos(dz / rad)
  u = (hh / (2 * np.pi) * w).astype(np.int64)
  v = (eps / np.pi * h).astype(np.int64)
  ok = (u < w) & (v < h) & (rad > 0) & (rad < DEPTH_SCALE + Z_TOLERANCE) & (cls != 0)
  pix, rad, cls, rgb = (v * w + u)[ok], rad[ok], cls[ok], rgb[ok]
  depth = np.full(h * w, DEPTH_SCALE)
  np.minimum.at(depth, pix, rad)
  front = rad < depth[pix] + Z_TOLERANCE
  sem = np.zeros(h * w, np.uint8)
  np.maximum.at(sem, pix[front], cls[front])
  out_rgb = np.zeros((h * w, 3), np.uint8)
  for ch in range(3):
    np.maximum.at(out_rgb[:, ch], pix[front], rgb[front, ch])
  return depth / DEPTH_SCALE, sem, out_rgb


def reproject(frames, h):
  clouds = [unproject(d, c, rgb, p) for (d, c, rgb), p in zip(frames, SOURCES)]
  pts = np.concatenate([c[0] for c in clouds])
  cls = np.concatenate([c[1] for c in clouds])
  rgb = np.concatenate([c[2] for c in clouds])
  return splat(pts, cls, rgb, TARGET, h)


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("heights", type=int, nargs="*", default=[256, 512])
  ap.add_argument("--repeats", type=int, default=7)
  args = ap.parse_args()
  print(f"numpy {np.__version__}")
  for h in args.heights:
    frames = [render(h, p) for p in SOURCES]
    depth, sem, _ = reproject(frames, h)
    times, cpu = [], []
    for _ in range(args.repeats):
      t0, c0 = time.perf_counter(), time.process_time()
      reproject(frames, h)
      times.append(time.perf_counter() - t0)
      cpu.append(time.process_time() - c0)
    times.sort()
    cpu.sort()
    src_pixels = len(SOURCES) * h * 2 * h
    print(f"{h}x{2 * h} K=2: min {times[0] * 1e3:.1f} ms, median {times[len(times) // 2] * 1e3:.1f} ms, "
          f"{times[0] * 1e9 / src_pixels:.1f} ns/source pixel (CPU time min {cpu[0] * 1e3:.1f} ms); "
          f"valid target pixels {int((sem > 0).sum())}")


if __name__ == "__main__":
  main()
