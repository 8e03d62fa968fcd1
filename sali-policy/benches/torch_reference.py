# Plain-PyTorch timing of DUET-shaped modes, for side-by-side ratios with examples/time_modes.rs.
# Own code written from shared/specs/DUET_SPEC.md (not DUET's), random weights, same shapes as the Rust side:
# batch 1, 20 tokens, 36 views, 8 global + 37 local tokens, D=768, 9/2/4 layers. Usage: python torch_reference.py [threads]
import math, statistics, sys, time
import torch
import torch.nn as nn
import torch.nn.functional as F

torch.manual_seed(0)
torch.set_num_threads(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
D, H, FF = 768, 12, 3072

class Attn(nn.Module):
    def __init__(s):
        super().__init__(); s.q = nn.Linear(D, D); s.k = nn.Linear(D, D); s.v = nn.Linear(D, D)
    def forward(s, x, ctx, mask):
        B, Lq, _ = x.shape; Lk = ctx.shape[1]
        q = s.q(x).view(B, Lq, H, 64).transpose(1, 2)
        k = s.k(ctx).view(B, Lk, H, 64).transpose(1, 2)
        v = s.v(ctx).view(B, Lk, H, 64).transpose(1, 2)
        p = torch.softmax(q @ k.transpose(-1, -2) / 8.0 + mask, -1)
        return (p @ v).transpose(1, 2).reshape(B, Lq, D)

class Out(nn.Module):
    def __init__(s, i=D):
        super().__init__(); s.dense = nn.Linear(i, D); s.ln = nn.LayerNorm(D, eps=1e-12)
    def forward(s, h, r): return s.ln(s.dense(h) + r)

class BertLayer(nn.Module):
    def __init__(s):
        super().__init__(); s.att = Attn(); s.ao = Out(); s.inter = nn.Linear(D, FF); s.out = Out(FF)
    def forward(s, x, m):
        a = s.ao(s.att(x, x, m), x); return s.out(F.gelu(s.inter(a)), a)

class XLayer(nn.Module):
    def __init__(s):
        super().__init__(); s.cross = Attn(); s.co = Out(); s.self_ = Attn(); s.so = Out(); s.inter = nn.Linear(D, FF); s.out = Out(FF)
    def forward(s, x, txt, tm, vm):
        x = s.co(s.cross(x, txt, tm), x); x = s.so(s.self_(x, x, vm), x); return s.out(F.gelu(s.inter(x)), x)

class Cls(nn.Module):
    def __init__(s, i=D):
        super().__init__(); s.net = nn.Sequential(nn.Linear(i, D), nn.ReLU(), nn.LayerNorm(D, eps=1e-12), nn.Linear(D, 1))
    def forward(s, x): return s.net(x).squeeze(-1)

class Model(nn.Module):
    def __init__(s):
        super().__init__()
        s.word = nn.Embedding(30522, D); s.pos = nn.Embedding(512, D); s.tt = nn.Embedding(2, D); s.eln = nn.LayerNorm(D, eps=1e-12)
        s.lang = nn.ModuleList([BertLayer() for _ in range(9)])
        s.img = nn.Linear(768, D); s.img_ln = nn.LayerNorm(D, eps=1e-12); s.loc = nn.Linear(7, D); s.loc_ln = nn.LayerNorm(D, eps=1e-12)
        s.nav = nn.Embedding(3, D); s.pln = nn.LayerNorm(D, eps=1e-12)
        layer = nn.TransformerEncoderLayer(D, H, FF, 0.0, activation="gelu", norm_first=True, batch_first=True)
        s.pano = nn.TransformerEncoder(layer, 2, norm=nn.LayerNorm(D, eps=1e-12), enable_nested_tensor=False)
        s.gpos = nn.Sequential(nn.Linear(7, D), nn.LayerNorm(D, eps=1e-12)); s.gstep = nn.Embedding(100, D)
        s.glayers = nn.ModuleList([XLayer() for _ in range(4)])
        s.vpos = nn.Sequential(nn.Linear(14, D), nn.LayerNorm(D, eps=1e-12))
        s.llayers = nn.ModuleList([XLayer() for _ in range(4)])
        s.gh = Cls(); s.lh = Cls(); s.fuse = Cls(2 * D)

    def language(s, ids, masks):
        x = s.eln(s.word(ids) + s.pos(torch.arange(ids.shape[1]))[None] + s.tt(torch.zeros_like(ids)))
        m = ((1 - masks.float()) * -10000.0)[:, None, None]
        for l in s.lang: x = l(x, m)
        return x

    def panorama(s, fts, loc, nav, lens):
        x = s.img_ln(s.img(fts)) + s.loc_ln(s.loc(loc)) + s.nav(nav) + s.tt(torch.ones(1, 1, dtype=torch.long))
        x = s.pln(x)
        masks = torch.arange(x.shape[1])[None] < lens[:, None]
        return s.pano(x, src_key_padding_mask=~masks), masks

    def navigation(s, txt, tmask, g_img, g_step, g_pos, g_mask, g_dist, g_vis, v_img, v_pos, v_mask, v_nav, cand):
        tm = ((1 - tmask.float()) * -10000.0)[:, None, None]
        g = g_img + s.gstep(g_step) + s.gpos(g_pos)
        gm = ((1 - g_mask.float()) * -10000.0)[:, None, None] + (-0.3 * g_dist + 0.2)[:, None]
        for l in s.glayers: g = l(g, txt, tm, gm)
        v = v_img + s.vpos(v_pos)
        vm = ((1 - v_mask.float()) * -10000.0)[:, None, None]
        for l in s.llayers: v = l(v, txt, tm, vm)
        w = torch.sigmoid(s.fuse(torch.cat([g[:, 0], v[:, 0]], 1)))[:, None]
        gl = s.gh(g) * w; gl.masked_fill_(g_vis, -float("inf")); gl.masked_fill_(~g_mask, -float("inf"))
        ll = s.lh(v) * (1 - w); ll.masked_fill_(~v_nav, -float("inf"))
        fused = gl.clone(); fused[:, 0] += ll[:, 0]
        bw = 0; tmp = {}
        for j, k in enumerate(cand[0].tolist()):
            if j == 0: continue
            if g_vis[0, k]: bw += ll[0, j]
            else: tmp[k] = ll[0, j]
        for k in range(1, fused.shape[1]):
            if not g_vis[0, k]: fused[0, k] += tmp.get(k, bw)
        return fused

def timeit(f, n=20):
    f(); f()
    ts = []
    for _ in range(n):
        t = time.perf_counter(); f(); ts.append((time.perf_counter() - t) * 1e3)
    return statistics.median(ts), min(ts)

m = Model().eval()
ids = torch.randint(1000, 30000, (1, 20)); tmask = torch.ones(1, 20, dtype=torch.bool)
fts = torch.randn(1, 36, 768); loc = torch.randn(1, 36, 7); nav = torch.zeros(1, 36, dtype=torch.long); nav[0, :4] = 1
lens = torch.tensor([36])
lg, lv = 8, 37
g_img = torch.randn(1, lg, D); g_step = torch.zeros(1, lg, dtype=torch.long); g_step[0, 1] = 1
g_pos = torch.randn(1, lg, 7); g_mask = torch.ones(1, lg, dtype=torch.bool); g_dist = torch.rand(1, lg, lg) * 5
g_vis = torch.zeros(1, lg, dtype=torch.bool); g_vis[0, 1] = True
v_img = torch.randn(1, lv, D); v_pos = torch.randn(1, lv, 14); v_mask = torch.ones(1, lv, dtype=torch.bool)
v_nav = torch.zeros(1, lv, dtype=torch.bool); v_nav[0, :5] = True
cand = torch.tensor([[-1, 2, 3, 4, 5]])
with torch.inference_mode():
    txt = m.language(ids, tmask)
    res = {
        "language_20": timeit(lambda: m.language(ids, tmask)),
        "panorama_36": timeit(lambda: m.panorama(fts, loc, nav, lens)),
        "navigation_8_37": timeit(lambda: m.navigation(txt, tmask, g_img, g_step, g_pos, g_mask, g_dist, g_vis, v_img, v_pos, v_mask, v_nav, cand)),
    }
print(f"torch {torch.__version__} threads {torch.get_num_threads()}")
for k, (med, mn) in res.items():
    print(f"{k:<18} median {med:8.2f} ms  min {mn:8.2f} ms")
