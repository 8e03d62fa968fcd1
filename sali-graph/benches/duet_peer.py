"""DUET's side of `benches/memory.rs`: its own Python GraphMap on the same kind of workload.

One step = `GraphMap.update_graph` at the new node, the rollout's node bookkeeping (step id, node
embeddings), and the graph-side inputs of `_nav_gmap_variable` / `_nav_vp_variable` (vpid order,
step ids, node embeddings, `get_pos_fts`, the pair-distance loop, `vp_pos_fts`), at >= 100 real
nodes, D = 768, 36 panorama tokens. DUET builds the final tensors with torch; torch is not needed
for the graph work, so this uses numpy arrays for the embeddings (same arithmetic, no GPU).

DUET's code is not part of this repository: point `--graph-utils` at
`map_nav_src/models/graph_utils.py` of a cshizhe/VLN-DUET checkout (tested at commit 93e8b23).

    python3 sali-graph/benches/duet_peer.py --graph-utils VLN-DUET/map_nav_src/models/graph_utils.py
"""

import argparse
import copy
import importlib.util
import math
import statistics
import time

import numpy as np

DIM = 768
REAL = 100


def load_graph_utils(path):
    spec = importlib.util.spec_from_file_location("duet_graph_utils", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def grid_world(rng, side):
    """A side x side lattice 2 m apart with jitter, 4-connected (as tests/common/world.rs)."""
    positions = []
    for r in range(side):
        for c in range(side):
            positions.append((
                2.0 * c + rng.uniform(-0.3, 0.3),
                2.0 * r + rng.uniform(-0.3, 0.3),
                rng.uniform(-0.1, 0.1),
            ))
    adjacency = [[] for _ in positions]
    for r in range(side):
        for c in range(side):
            i = r * side + c
            if c + 1 < side:
                adjacency[i].append(i + 1)
                adjacency[i + 1].append(i)
            if r + 1 < side:
                adjacency[i].append(i + side)
                adjacency[i + side].append(i)
    return positions, adjacency


def observation(positions, adjacency, i, heading, elevation):
    return {
        "viewpoint": "vp%03d" % i,
        "position": positions[i],
        "heading": heading,
        "elevation": elevation,
        "candidate": [
            {"viewpointId": "vp%03d" % j, "position": positions[j]} for j in adjacency[i]
        ],
    }


def bookkeeping(gmap, ob, t, pano_embeds, n_valid):
    """The rollout's per-step node updates (agent.py, GMapNavAgent.rollout)."""
    gmap.node_step_ids[ob["viewpoint"]] = t + 1
    avg = pano_embeds[:n_valid].sum(0) / n_valid
    gmap.update_node_embed(ob["viewpoint"], avg, rewrite=True)
    for j, cc in enumerate(ob["candidate"]):
        if not gmap.graph.visited(cc["viewpointId"]):
            gmap.update_node_embed(cc["viewpointId"], pano_embeds[j].copy())


def graph_inputs(gmap, ob, n_tokens):
    """The graph-side inputs of _nav_gmap_variable and _nav_vp_variable for one sample."""
    visited, unvisited = [], []
    for k in gmap.node_positions.keys():
        (visited if gmap.graph.visited(k) else unvisited).append(k)
    vpids = [None] + visited + unvisited
    step_ids = [gmap.node_step_ids.get(vp, 0) for vp in vpids]
    node_embeds = [gmap.get_node_embed(vp) for vp in vpids[1:]]
    embeds = np.stack([np.zeros_like(node_embeds[0])] + node_embeds)
    pos_fts = gmap.get_pos_fts(ob["viewpoint"], vpids, ob["heading"], ob["elevation"])
    pair = np.zeros((len(vpids), len(vpids)), dtype=np.float32)
    for i in range(1, len(vpids)):
        for j in range(i + 1, len(vpids)):
            pair[i, j] = pair[j, i] = gmap.graph.distance(vpids[i], vpids[j])
    cands = [cc["viewpointId"] for cc in ob["candidate"]]
    cand_fts = gmap.get_pos_fts(ob["viewpoint"], cands, ob["heading"], ob["elevation"])
    start_fts = gmap.get_pos_fts(ob["viewpoint"], [gmap.start_vp], ob["heading"], ob["elevation"])
    vp_pos = np.zeros((n_tokens + 1, 14), dtype=np.float32)
    vp_pos[:, :7] = start_fts
    vp_pos[1:len(cand_fts) + 1, 7:] = cand_fts
    return vpids, step_ids, embeds, pos_fts, pair, vp_pos


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--graph-utils", required=True, help="path to DUET's graph_utils.py")
    parser.add_argument("--iters", type=int, default=200, help="timed steps")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    gu = load_graph_utils(args.graph_utils)

    rng = np.random.default_rng(args.seed)
    positions, adjacency = grid_world(rng, 12)
    ob = observation(positions, adjacency, 0, rng.uniform(0, 2 * math.pi), 0.0)
    gmap = gu.GraphMap(ob["viewpoint"])
    gmap.update_graph(ob)
    t = 0
    tokens = rng.uniform(-1, 1, size=(36, DIM)).astype(np.float32)
    bookkeeping(gmap, ob, t, tokens, 36)

    def next_obs(gmap):
        unvisited = [k for k in gmap.node_positions if not gmap.graph.visited(k)]
        target = unvisited[int(rng.integers(len(unvisited)))]
        heading = int(rng.integers(12)) * math.radians(30)
        elevation = (int(rng.integers(3)) - 1) * math.radians(30)
        return observation(positions, adjacency, int(target[2:]), heading, elevation)

    while len(gmap.node_positions) < REAL:
        ob = next_obs(gmap)
        gmap.update_graph(ob)
        t += 1
        bookkeeping(gmap, ob, t, tokens, 36)

    step_ob = next_obs(gmap)
    times = []
    for _ in range(args.iters):
        g = copy.deepcopy(gmap)
        start = time.perf_counter()
        g.update_graph(step_ob)
        bookkeeping(g, step_ob, t + 1, tokens, 36)
        graph_inputs(g, step_ob, 36)
        times.append(time.perf_counter() - start)
    print("DUET GraphMap (Python %s, numpy %s): %d real nodes, D = %d" % (
        __import__("platform").python_version(), np.__version__, len(gmap.node_positions), DIM))
    print("update+inputs per step: median %.3f ms, min %.3f ms over %d steps" % (
        1e3 * statistics.median(times), 1e3 * min(times), len(times)))


if __name__ == "__main__":
    main()
