"""PyTorch peer of sali-imagine's five imagination networks, for speed comparison on the CPU.

The same architectures as `sali-imagine/src/{inpaint,room,spade,waypoint,nn}.rs` at their default configs
(64 x 128 panoramas), layer for layer: the same convolutions (circular width padding, zero height padding),
kernels, strides and channels, GroupNorm with `groups_for`'s rule, parameter-free instance norm in SPADE and the
discriminator, spectral norm (one power iteration per forward) on discriminator layers 1.., LayerNorm in the
waypoint BERT with the +/-1 circular attention mask, Multi-SPADE blocks with a partial convolution on the guidance,
and the inpainter's gated `sigma * C_S + (1 - sigma) * C_F` output. Weights differ (random init); FLOPs do not.
Parameter counts are asserted equal to the Rust ones.

It times, batch 1, after warm-up, best and median of N runs: each model's forward (under no_grad), one AdamW
training step per model with the losses of `examples/model_sizes.rs`, and one imagined node (inpaint + softmax +
room + refine + spade + waypoint, what `ImaginationTree::imagine_at` runs per node, without the splatting).

Setup and run (see benches/README.md):
    python3 -m venv /work/peers/torchenv && /work/peers/torchenv/bin/pip install torch
    /work/peers/torchenv/bin/python sali-imagine/benches/torch_peer.py --runs 10 --threads 2
Prints a table and one line `JSON {...}` (milliseconds).
"""

import argparse
import json
import math
import os
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

H, W = 64, 128
CLASSES = 42
ROOMS = 12

# Parameter counts printed by `cargo run -p sali-imagine --example model_sizes` (the discriminator's includes
# the spectral-norm vectors `weight_u`, which live in the Rust VarMap; here they are buffers).
RUST_COUNTS = {
    "inpaint": 470_158,
    "room": 136_092,
    "spade": 703_187,
    "discriminator": 107_938,
    "waypoint": 135_688,
}


# ---------------------------------------------------------------- building blocks (nn.rs)


def groups_for(channels):
    for g in (8, 4, 2):
        if channels % g == 0 and channels // g >= 8:
            return g
    return 1


class Conv(nn.Module):
    """Explicit padding then an unpadded conv: circular along the width, zeros along the height (`Pad::Circular`),
    or zeros everywhere (`Pad::Zeros`)."""

    def __init__(self, cin, cout, k=3, stride=1, pad=1, circular=True, bias=True):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride=stride, padding=0, bias=bias)
        self.pad, self.circular = pad, circular

    def padded(self, x):
        p = self.pad
        if p == 0:
            return x
        if self.circular:
            x = F.pad(x, (0, 0, p, p))
            return F.pad(x, (p, p, 0, 0), mode="circular")
        return F.pad(x, (p, p, p, p))

    def forward(self, x):
        return self.conv(self.padded(x))


class ConvNormAct(nn.Module):
    def __init__(self, cin, cout, stride=1):
        super().__init__()
        self.conv = Conv(cin, cout, stride=stride)
        self.norm = nn.GroupNorm(groups_for(cout), cout, eps=1e-5)

    def forward(self, x):
        return F.relu(self.norm(self.conv(x)))


class ResBlock(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.a = ConvNormAct(c, c)
        self.conv = Conv(c, c)
        self.norm = nn.GroupNorm(groups_for(c), c, eps=1e-5)

    def forward(self, x):
        return F.relu(self.norm(self.conv(self.a(x))) + x)


def upsample2(x):
    return F.interpolate(x, scale_factor=2, mode="nearest")


def resize_nearest(x, h, w):
    if x.shape[2:] == (h, w):
        return x
    return F.interpolate(x, size=(h, w), mode="nearest")


def instance_norm(x):
    return F.instance_norm(x, eps=1e-5)


# ---------------------------------------------------------------- inpaint.rs


class Inpainter(nn.Module):
    def __init__(self, classes=CLASSES, base=16, max_c=64, levels=3, noise=1):
        super().__init__()
        ch = lambda l: min(base << l, max_c)  # noqa: E731
        cin = classes + 2 + noise
        out = classes + 1
        self.classes = classes
        self.stem = ConvNormAct(cin, ch(0))
        self.down = nn.ModuleList()
        self.up = nn.ModuleList()
        for l in range(1, levels + 1):
            a, b = ch(l - 1), ch(l)
            self.down.append(nn.Sequential(ConvNormAct(a, b, stride=2), ResBlock(b)))
            self.up.append(nn.ModuleList([ConvNormAct(b + a, a), ResBlock(a)]))
        self.final = Conv(ch(0), out)
        self.shortcut = Conv(cin, out)
        self.gate0 = Conv(cin, ch(0))
        self.gate1 = Conv(ch(0), 1)

    def forward(self, x):
        skips = [self.stem(x)]
        for d in self.down:
            skips.append(d(skips[-1]))
        y = skips.pop()
        for conv, res in reversed(self.up):
            y = res(conv(torch.cat([upsample2(y), skips.pop()], 1)))
        c_f = self.final(y)
        c_s = self.shortcut(x)
        gate = torch.sigmoid(self.gate1(F.relu(self.gate0(x))))
        blend = c_s * gate + c_f * (1.0 - gate)
        k = self.classes
        return blend[:, :k], torch.sigmoid(blend[:, k : k + 1]), gate


def inpaint_loss(logits, depth, t_sem, t_depth, lam=0.5):
    ce = F.cross_entropy(logits, t_sem)
    valid = (t_depth > 0).float()
    count = valid.sum().item()
    l1 = ((depth - t_depth).abs() * valid).sum() / count if count > 0 else torch.zeros(())
    return lam * ce + (1 - lam) * l1


# ---------------------------------------------------------------- room.rs


class RoomTypeModel(nn.Module):
    def __init__(self, classes=CLASSES, rooms=ROOMS, base=16, max_c=64, levels=4, hidden=64):
        super().__init__()
        ch = lambda l: min(base << l, max_c)  # noqa: E731

        def encoder(cin):
            layers, c = [], cin
            for l in range(levels):
                layers.append(ConvNormAct(c, ch(l), stride=2))
                c = ch(l)
            return nn.Sequential(*layers)

        self.semantic = encoder(classes)
        self.depth = encoder(1)
        last = ch(levels - 1)
        self.fuse = nn.Linear(2 * last, hidden)
        self.head = nn.Linear(hidden, rooms)

    def forward(self, sem, depth):
        f = torch.cat([self.semantic(sem).mean((2, 3)), self.depth(depth).mean((2, 3))], 1)
        return self.head(F.relu(self.fuse(f)))


# ---------------------------------------------------------------- spade.rs


class PartialConv(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = Conv(cin, cout, bias=False)
        self.register_buffer("ones", torch.ones(1, 1, 3, 3))

    def forward(self, x, mask):
        y = self.conv(x * mask)
        msum = F.conv2d(self.conv.padded(mask), self.ones)
        seen = (msum > 0).float()
        scale = (1.0 / msum.clamp(min=1.0)) * 9.0 * seen
        return y * scale


class MultiSpade(nn.Module):
    def __init__(self, structure_c, hidden, channels):
        super().__init__()
        self.seg_shared = Conv(structure_c, hidden)
        self.seg_gamma = Conv(hidden, channels)
        self.seg_beta = Conv(hidden, channels)
        self.guide_shared = PartialConv(3, hidden)
        self.guide_gamma = Conv(hidden, channels)
        self.guide_beta = Conv(hidden, channels)

    def forward(self, x, cond):
        h, w = x.shape[2:]
        seg = resize_nearest(cond[0], h, w)
        rgb = resize_nearest(cond[1], h, w)
        mask = resize_nearest(cond[2], h, w)
        a = F.relu(self.seg_shared(seg))
        y = instance_norm(x) * (self.seg_gamma(a) + 1.0) + self.seg_beta(a)
        g = F.relu(self.guide_shared(rgb, mask))
        return y * (self.guide_gamma(g) + 1.0) + self.guide_beta(g)


class SpadeResBlock(nn.Module):
    def __init__(self, structure_c, hidden, cin, cout):
        super().__init__()
        mid = min(cin, cout)
        self.learned = cin != cout
        if self.learned:
            self.norm_s = MultiSpade(structure_c, hidden, cin)
            self.conv_s = Conv(cin, cout, k=1, pad=0, circular=False, bias=False)
        self.norm_0 = MultiSpade(structure_c, hidden, cin)
        self.conv_0 = Conv(cin, mid)
        self.norm_1 = MultiSpade(structure_c, hidden, mid)
        self.conv_1 = Conv(mid, cout)

    def forward(self, x, cond):
        s = self.conv_s(self.norm_s(x, cond)) if self.learned else x
        y = self.conv_0(F.leaky_relu(self.norm_0(x, cond), 0.2))
        y = self.conv_1(F.leaky_relu(self.norm_1(y, cond), 0.2))
        return s + y


class SpadeGenerator(nn.Module):
    def __init__(self, classes=CLASSES, height=H, base=16, max_c=64, upsamples=4, hidden=16):
        super().__init__()
        ch = lambda l: min(base << (upsamples - l), max_c)  # noqa: E731
        sc = classes + 1
        self.trunk = (height >> upsamples, (2 * height) >> upsamples)
        self.head = Conv(4, ch(0))
        blocks = [SpadeResBlock(sc, hidden, ch(0), ch(0))]
        for l in range(1, upsamples + 1):
            blocks.append(SpadeResBlock(sc, hidden, ch(l - 1), ch(l)))
        self.blocks = nn.ModuleList(blocks)
        self.out = Conv(ch(upsamples), 3)

    def forward(self, structure, guide_rgb, guide_mask):
        cond = (structure, guide_rgb, guide_mask)
        guide = torch.cat([guide_rgb * guide_mask, guide_mask], 1)
        x = self.head(resize_nearest(guide, *self.trunk))
        x = self.blocks[0](x, cond)
        for b in self.blocks[1:]:
            x = b(upsample2(x), cond)
        y = torch.tanh(self.out(F.leaky_relu(x, 0.2)))
        return (y + 1.0) * 0.5


class PatchGan(nn.Module):
    def __init__(self, cin, base=16, layers=3):
        super().__init__()
        conv = lambda a, b, s: Conv(a, b, k=4, stride=s, pad=2, circular=False)  # noqa: E731
        self.layers = nn.ModuleList([conv(cin, base, 2)])
        c = base
        for i in range(1, layers):
            o = min(2 * c, 8 * base)
            stride = 1 if i + 1 == layers else 2
            layer = conv(c, o, stride)
            # One power iteration per training forward (Rust's SnConv iterates on every call).
            layer.conv = nn.utils.parametrizations.spectral_norm(layer.conv, n_power_iterations=1, eps=1e-10)
            self.layers.append(layer)
            c = o
        self.out = conv(c, 1, 1)

    def forward(self, x):
        feats, y = [], x
        for i, l in enumerate(self.layers):
            y = F.leaky_relu(l(y) if i == 0 else instance_norm(l(y)), 0.2)
            feats.append(y)
        feats.append(self.out(y))
        return feats


class Discriminator(nn.Module):
    def __init__(self, cin=3 + CLASSES + 1, scales=2):
        super().__init__()
        self.scales = nn.ModuleList([PatchGan(cin) for _ in range(scales)])

    def forward(self, x):
        out, y = [], x
        for s, d in enumerate(self.scales):
            if s > 0:
                y = F.avg_pool2d(y, 2)
            out.append(d(y))
        return out


def discriminator_loss(real, fake):
    terms = [F.relu(1.0 - r[-1]).mean() + F.relu(1.0 + f[-1]).mean() for r, f in zip(real, fake)]
    return torch.stack(terms).sum() / len(real)


def generator_loss(fake, real, d_real, d_fake, gan_w=1.0, fm_w=10.0, l1_w=10.0):
    n = len(d_fake)
    gan = sum(-f[-1].mean() for f in d_fake) / n
    fm = sum(sum((fj - rj.detach()).abs().mean() for rj, fj in zip(r[:-1], f[:-1])) for r, f in zip(d_real, d_fake)) / n
    l1 = (fake - real).abs().mean()
    return gan * gan_w + fm * fm_w + l1 * l1_w


# ---------------------------------------------------------------- waypoint.rs

SECTORS, ANGLE_BINS, DIST_BINS, OFFSET = 12, 120, 12, 5


def sector_pool(width):
    m = torch.zeros(width, SECTORS)
    for k in range(SECTORS):
        for c in range(width):
            theta = 360.0 * (c + 0.5) / width - 180.0
            delta = (theta - 30.0 * k) % 360.0
            delta = min(delta, 360.0 - delta)
            m[c, k] = max(1.0 - delta / 30.0, 0.0)
        m[:, k] /= m[:, k].sum()
    return m


class BertLayer(nn.Module):
    def __init__(self, hidden, heads, ffn):
        super().__init__()
        self.heads = heads
        self.query, self.key, self.value = (nn.Linear(hidden, hidden) for _ in range(3))
        self.output_attn = nn.Linear(hidden, hidden)
        self.ln1 = nn.LayerNorm(hidden, eps=1e-12)
        self.intermediate = nn.Linear(hidden, ffn)
        self.output = nn.Linear(ffn, hidden)
        self.ln2 = nn.LayerNorm(hidden, eps=1e-12)

    def forward(self, x, mask):
        b, n, h = x.shape
        d = h // self.heads
        split = lambda t: t.view(b, n, self.heads, d).transpose(1, 2)  # noqa: E731
        q, k, v = split(self.query(x)), split(self.key(x)), split(self.value(x))
        scores = q @ k.transpose(-1, -2) / math.sqrt(d) + mask
        att = (scores.softmax(-1) @ v).transpose(1, 2).reshape(b, n, h)
        x = self.ln1(self.output_attn(att) + x)
        f = self.output(F.gelu(self.intermediate(x)))
        return self.ln2(f + x)


class WaypointModel(nn.Module):
    def __init__(self, height=H, base=16, levels=3, hidden=64, heads=4, layers=2, ffn=128):
        super().__init__()
        enc, c = [], 4
        for l in range(levels):
            enc.append(ConvNormAct(c, base << l, stride=2))
            c = base << l
        self.encoder = nn.Sequential(*enc)
        rows = height >> levels
        self.register_buffer("pool", sector_pool((2 * height) >> levels))
        self.embed = nn.Linear(c * rows, hidden)
        self.layers = nn.ModuleList([BertLayer(hidden, heads, ffn) for _ in range(layers)])
        self.head0 = nn.Linear(hidden, hidden)
        self.head1 = nn.Linear(hidden, (ANGLE_BINS // SECTORS) * DIST_BINS)
        mask = torch.full((SECTORS, SECTORS), -10000.0)
        for i in range(SECTORS):
            for j in (i, (i + 1) % SECTORS, (i - 1) % SECTORS):
                mask[i, j] = 0.0
        self.register_buffer("mask", mask)

    def forward(self, rgbd):
        b = rgbd.shape[0]
        y = self.encoder(rgbd)
        _, c, rows, w = y.shape
        tokens = (y.reshape(b * c * rows, w) @ self.pool).reshape(b, c * rows, SECTORS).transpose(1, 2)
        x = F.relu(self.embed(tokens))
        for l in self.layers:
            x = l(x, self.mask)
        raw = self.head1(F.relu(self.head0(x))).reshape(b, ANGLE_BINS, DIST_BINS)
        return torch.cat([raw[:, OFFSET:], raw[:, :OFFSET]], 1)


def waypoint_loss(logits, target):
    return ((logits - target) ** 2).sum() / (logits.shape[0] * ANGLE_BINS)


# ---------------------------------------------------------------- timing


def count(model):
    n = sum(p.numel() for p in model.parameters())
    # Spectral-norm u vectors are VarMap entries in Rust (`weight_u`), buffers here.
    n += sum(b.numel() for name, b in model.named_buffers() if name.endswith("_u"))
    return n


def timed(f, runs):
    f()  # warm-up
    f()
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        ts.append((time.perf_counter() - t) * 1e3)
    return min(ts), statistics.median(ts)


def step_fn(model, loss_fn, others=()):
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=0.01)

    def step():
        opt.zero_grad(set_to_none=True)
        for o in others:  # Rust's backward also computes these grads (no optimiser steps them)
            o.zero_grad(set_to_none=True)
        loss_fn().backward()
        opt.step()

    return step


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    zeros = lambda c: torch.zeros(1, c, H, W)  # noqa: E731

    inpaint, room, spade = Inpainter(), RoomTypeModel(), SpadeGenerator()
    disc, waypoint = Discriminator(), WaypointModel()
    models = {"inpaint": inpaint, "room": room, "spade": spade, "discriminator": disc, "waypoint": waypoint}
    counts = {k: count(m) for k, m in models.items()}
    for k, n in counts.items():
        assert n == RUST_COUNTS[k], f"{k}: torch {n} parameters, Rust {RUST_COUNTS[k]}"

    x_in = zeros(CLASSES + 3)
    t_sem, t_depth = torch.zeros(1, H, W, dtype=torch.long), zeros(1)
    s_room, d_room = zeros(CLASSES), zeros(1)
    cond = (zeros(CLASSES + 1), zeros(3), zeros(1))
    real = zeros(3)
    x_d = zeros(3 + CLASSES + 1)
    x_w, t_w = zeros(4), torch.zeros(1, ANGLE_BINS, DIST_BINS)
    d_in = lambda rgb: torch.cat([rgb, cond[0]], 1)  # noqa: E731

    def no_grad(f):
        def g():
            with torch.no_grad():
                return f()

        return g

    forward = {
        "inpaint": no_grad(lambda: inpaint(x_in)),
        "room": no_grad(lambda: room(s_room, d_room)),
        "spade": no_grad(lambda: spade(*cond)),
        "discriminator": no_grad(lambda: disc(x_d)),
        "waypoint": no_grad(lambda: waypoint(x_w)),
    }

    def g_loss():
        fake = spade(*cond)
        return generator_loss(fake, real, disc(d_in(real)), disc(d_in(fake)))

    with torch.no_grad():
        fixed_fake = spade(*cond)
    step = {
        "inpaint": step_fn(inpaint, lambda: inpaint_loss(*inpaint(x_in)[:2], t_sem, t_depth)),
        "room": step_fn(room, lambda: F.cross_entropy(room(s_room, d_room), torch.zeros(1, dtype=torch.long))),
        "spade": step_fn(spade, g_loss, others=(disc,)),
        "discriminator": step_fn(disc, lambda: discriminator_loss(disc(d_in(real)), disc(d_in(fixed_fake)))),
        "waypoint": step_fn(waypoint, lambda: waypoint_loss(waypoint(x_w), t_w)),
    }

    # One imagined node, as imagine_at: the structure input (one-hot guidance, depth/10, validity, noise),
    # inpaint, softmax, room model, refinement by the object weights, argmax -> one-hot conditioning, SPADE, and
    # the waypoint model on the imagined RGB-D.
    object_w = (torch.arange(ROOMS * CLASSES) % 5).float().reshape(ROOMS, CLASSES) * 0.25
    g_sem = torch.ones(1, H, W, dtype=torch.long)
    g_depth, g_valid = torch.full((1, 1, H, W), 0.2), torch.ones(1, 1, H, W)
    g_rgb = torch.full((1, 3, H, W), 0.5)

    @torch.no_grad()
    def node():
        onehot = F.one_hot(g_sem, CLASSES).permute(0, 3, 1, 2).float()
        x = torch.cat([onehot, g_depth, g_valid, torch.randn(1, 1, H, W)], 1)
        logits, depth, _ = inpaint(x)
        probs = logits.softmax(1)
        r = room(probs, depth).argmax(1)
        probs = probs * (1.0 + object_w[r]).reshape(1, CLASSES, 1, 1)
        sem = F.one_hot(probs.argmax(1), CLASSES).permute(0, 3, 1, 2).float()
        rgb = spade(torch.cat([sem, depth], 1), g_rgb, g_valid)
        return waypoint(torch.cat([rgb, depth.clamp(0, 1)], 1))

    rows = {}
    for k in models:
        rows[k] = {"parameters": counts[k]}
        rows[k]["forward"] = timed(forward[k], args.runs)
        rows[k]["step"] = timed(step[k], args.runs)
    node_t = timed(node, args.runs)

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {args.runs} runs, ms best / median")
    print(f"{'model':<14}{'parameters':>11}{'forward':>18}{'step':>20}")
    for k, r in rows.items():
        f, s = r["forward"], r["step"]
        print(f"{k:<14}{r['parameters']:>11,}{f[0]:>10.2f} /{f[1]:>7.2f}{s[0]:>11.2f} /{s[1]:>8.2f}")
    print(f"{'imagined node':<14}{'':>11}{node_t[0]:>10.2f} /{node_t[1]:>7.2f}")
    out = {"peer": "torch", "version": torch.__version__, "threads": torch.get_num_threads(), "runs": args.runs}
    # OpenMP's default is to spin at barriers, which collapses on an oversubscribed host; PASSIVE sleeps.
    out["omp_wait_policy"] = os.environ.get("OMP_WAIT_POLICY", "default")
    for k, r in rows.items():
        out[f"{k}.forward"] = {"best": round(r["forward"][0], 3), "median": round(r["forward"][1], 3)}
        out[f"{k}.step"] = {"best": round(r["step"][0], 3), "median": round(r["step"][1], 3)}
    out["node"] = {"best": round(node_t[0], 3), "median": round(node_t[1], 3)}
    print("JSON " + json.dumps(out))


if __name__ == "__main__":
    main()
