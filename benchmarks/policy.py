"""Speed of the learned prior, printed as JSON.

For every registered model (``learned_prior.models.MODELS``), built one at a time and freed
before the next:

- parameters and weight bytes (fp32 parameters; buffers such as the adjacency apart);
- batch-1 forward latency p50/p99 under ``torch.inference_mode()`` (``--repeats``, default 200;
  the paper-sized model-i, -ii, -iii, ~60-150 ms a pass: ``--paper-repeats``, default 30);
- training samples per second: forward, backward and Adam step on random inputs of the right
  shapes, batch 100 for every model (``--train-repeats`` steps, default 20; paper-sized:
  ``--paper-train-repeats``, default 3, after one warm-up step).

For gcn-compact and model-i also the batch-1 latency of their ``InferencePlan``
(``learned_prior.inference``: the same forward with the normalisation folded into the weights)
and, on a CPU, of its ``NumpyPlan`` (``learned_prior.numpy_inference``: that plan run with numpy,
what ``GcnPolicy`` runs on a CPU), timed right after the plain forward; for gcn-compact its
**compute floor**: the plan's multiply-accumulates
per batch-1 pass (graph-layer transforms N C_in C_out, CSR propagations nnz x C on the side the
plan propagates, the per-node reduction, the FC layers) over this machine's MAC rate, taken in
the same run with the same thread count from the p50 of 500 dense sgemms (384 x 112) @
(112 x 112) (``gcn_compact_compute_floor``: ``floor_ms``, ``plan_p50_over_floor``; the min
sgemm time is reported beside). The floor is not reachable: the small-channel layers, the
sparse products and the batch-1 FC layers (matrix-vector products, bound by reading the
weights) run well below the sgemm's rate.

Also ``GcnPolicy`` with the shipped checkpoint (``learned_prior/data/gcn-compact.pt``):
``predict`` (numpy in, numpy out) and one 10 ms tick of a Simulator driving it from constant
sources, which is what the controller runs every 10 ms; and gcn-compact's six graph layers
with the dense ``A_hat`` (training), the CSR one (inference) and PyG's ``GCNConv``.

**model-i's memory-bandwidth bound.** At batch 1 every weight is read once per pass, so
``bound = weight bytes / bandwidth``. The bandwidth is measured in the same run, with the same
thread count, just before model-i is timed: ``dst.copy_(src)`` on two 1 GiB buffers, best of 8,
counted as STREAM counts a copy, bytes read + bytes written (2 GiB a copy; the figure counted
as 1 GiB a copy, half of it, is reported beside). ``model_i_latency_over_bound`` is model-i's
p50 latency over the bound on the path GcnPolicy would run (``timed_path``; the p99 beside it,
every path's ratio in ``by_path_p50_over_bound``).

Goals (the ``goals`` section says whether each is met): gcn-compact's batch-1 p99 under 1 ms,
judged on the path the policy runs (``gcn_compact_p99_path``: the NumpyPlan on a CPU, the
InferencePlan elsewhere; the plain forward's and the torch plan's p99 beside); model-i's latency within 1.15x of the bound.

    python benchmarks/policy.py [--skip-paper-size] [--repeats 200] [--paper-repeats 30]
                                [--threads K] [--device cpu|cuda] [--layout paper-384]

Timings on a shared machine are noisy: the JSON records the load average before and after.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import sys
import time

import numpy as np
import torch
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from torch_geometric.nn import GCNConv

from learned_prior.checkpoint import CheckpointError
from learned_prior.graph import build_graph
from learned_prior.inference import InferencePlan
from learned_prior.models import MODELS, count_parameters, model_config
from learned_prior.numpy_inference import NumpyPlan, set_blas_threads
from learned_prior.policy import DEFAULT_CHECKPOINT, GcnPolicy
from learned_prior.registry import build_model
from plant.skin_layout import load_layout

PAPER_SIZE = ("model-i", "model-ii", "model-iii")
GOAL_GCN_COMPACT_P99_MS = 1.0
GOAL_MODEL_I_OVER_BOUND = 1.15
COPY_BYTES = 1 << 30
FLOOR_SGEMM = (384, 112, 112)  # (M, K, N): one of gcn-compact's 112 -> 112 graph-layer transforms
FLOOR_REPEATS = 500
TRAIN_BATCH = 100
EPOCH_SAMPLES = 18410  # the training split's size (for the epoch-time estimate)


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def _stats(samples_ms) -> dict:
    s = np.asarray(samples_ms)
    return {"p50_ms": round(float(np.percentile(s, 50)), 3), "p99_ms": round(float(np.percentile(s, 99)), 3),
            "mean_ms": round(float(s.mean()), 3), "min_ms": round(float(s.min()), 3), "repeats": len(s)}


def _time(fn, repeats: int, device, warmup: int = 10) -> dict:
    for _ in range(warmup):
        fn()
    _sync(device)
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        _sync(device)
        samples.append((time.perf_counter() - start) * 1e3)
    return _stats(samples)


def _inputs(batch, n, device, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(batch, n, 3, generator=g).to(device), torch.rand(batch, 16, generator=g).to(device),
            torch.rand(batch, 6, generator=g).round().to(device))


def _l3_cache() -> str:
    try:
        with open("/sys/devices/system/cpu/cpu0/cache/index3/size") as f:
            return f.read().strip()
    except OSError:
        return "unknown"


def _free(device):
    gc.collect()
    if device.type == "cuda":
        torch.cuda.empty_cache()


# ----------------------------------------------------------------------------- measurements


def copy_bandwidth(device, nbytes: int = COPY_BYTES, repeats: int = 8) -> dict:
    """``dst.copy_(src)`` on two ``nbytes`` buffers, best of ``repeats``."""
    src = torch.empty(nbytes, dtype=torch.uint8, device=device).fill_(1)  # fill: fault the pages in
    dst = torch.empty(nbytes, dtype=torch.uint8, device=device).fill_(0)
    dst.copy_(src)
    _sync(device)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        dst.copy_(src)
        _sync(device)
        times.append(time.perf_counter() - start)
    del src, dst
    _free(device)
    best = min(times)
    return {"method": f"dst.copy_(src), two {nbytes / 2**30:g} GiB uint8 buffers, best of {repeats}",
            "threads": torch.get_num_threads(), "buffer_bytes": nbytes,
            "best_copy_ms": round(best * 1e3, 2), "median_copy_ms": round(float(np.median(times)) * 1e3, 2),
            "gb_per_s": round(2 * nbytes / best / 1e9, 3),
            "gb_per_s_counting_copied_bytes_once": round(nbytes / best / 1e9, 3),
            "counted": "bytes read + bytes written (STREAM's copy), 2 x buffer_bytes per copy"}


def plan_macs(plan: InferencePlan, num_nodes: int) -> dict:
    """Multiply-accumulates of one batch-1 pass of ``plan``, by part."""
    adj = plan.adjacency
    nnz = adj._nnz() if adj.layout == torch.sparse_csr else int(torch.count_nonzero(adj))
    macs = {"graph_transforms": sum(num_nodes * wt.numel() for wt, _, _, _ in plan.layers),
            "propagations": sum(nnz * wt.shape[0 if first else 1] for wt, _, first, _ in plan.layers),
            "node_reduction": num_nodes * plan.reduce[0].numel() if plan.reduce is not None else 0,
            "fc_layers": sum(w.numel() for w, _, _ in plan.head)}
    macs["total"] = sum(macs.values())
    macs["propagations_counted"] = f"nnz x C on the side the plan propagates, nnz = {nnz}"
    return macs


def sgemm_rate(device, shape=FLOOR_SGEMM, repeats: int = FLOOR_REPEATS) -> dict:
    """This machine's multiply-accumulate rate from one dense sgemm (M, K) @ (K, N), p50 of ``repeats``."""
    m, k, n = shape
    a, b = torch.rand(m, k, device=device), torch.rand(k, n, device=device)
    with torch.inference_mode():
        t = _time(lambda: torch.mm(a, b), repeats, device, warmup=20)
    return {"sgemm": f"({m}x{k}) @ ({k}x{n}) fp32, torch.mm", "threads": torch.get_num_threads(),
            "p50_us": round(t["p50_ms"] * 1e3, 1), "min_us": round(t["min_ms"] * 1e3, 1), "repeats": repeats,
            "gmac_per_s_at_p50": round(m * k * n / (t["p50_ms"] * 1e6), 2),
            "gmac_per_s_at_min": round(m * k * n / (t["min_ms"] * 1e6), 2)}


def bench_model(name, layout, graph, device, repeats, train_repeats, train_warmup, warmup,
                with_plan: bool = False) -> dict:
    """Sizes, batch-1 forward latency and training speed; with ``with_plan``, also the batch-1
    latency of the model's InferencePlan (timed right after the forward) and its MAC count."""
    model = build_model(name, layout, graph=graph).to(device).eval()
    weight_bytes = sum(p.numel() * p.element_size() for p in model.parameters())
    out = {"weight_bytes": weight_bytes,
           "buffer_bytes": sum(b.numel() * b.element_size() for b in model.buffers())}
    x = _inputs(1, layout.num_taxels, device)

    def forward():
        with torch.inference_mode():
            model(*x)

    out["forward_batch1"] = _time(forward, repeats, device, warmup=warmup)
    if with_plan:
        plan = InferencePlan(model)

        def planned():
            with torch.inference_mode():
                plan(*x)

        out["plan_batch1"] = _time(planned, repeats, device, warmup=warmup)
        out["plan_macs_batch1"] = plan_macs(plan, layout.num_taxels)
        if device.type == "cpu":
            numpy_plan = NumpyPlan(plan)
            xn = [t[0].numpy() for t in x]
            out["numpy_plan_batch1"] = _time(lambda: numpy_plan(*xn), repeats, device, warmup=warmup)
            del numpy_plan
        del plan

    model.train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-5, betas=(0.9, 0.999), eps=1e-8)
    t, j, l = _inputs(TRAIN_BATCH, layout.num_taxels, device, seed=1)
    y = torch.rand(TRAIN_BATCH, 16, device=device)

    def step():
        loss = torch.mean((model.forward_normalized(t, j, l) - y) ** 2)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    train = _time(step, train_repeats, device, warmup=train_warmup)
    out["training"] = {"batch": TRAIN_BATCH, "step": train, "warmup_steps": train_warmup,
                       "samples_per_s": round(TRAIN_BATCH / (train["p50_ms"] / 1e3), 1),
                       "epoch_of_%d_samples_s" % EPOCH_SAMPLES:
                           round(train["p50_ms"] * np.ceil(EPOCH_SAMPLES / TRAIN_BATCH) / 1e3, 1)}
    return out  # the model and the optimizer's state go with this frame; the caller collects


def compute_floor(entry: dict, rate: dict) -> dict:
    """gcn-compact's batch-1 compute floor: its plan's MACs at the sgemm's rate (p50)."""
    macs = entry["plan_macs_batch1"]["total"]
    floor_ms = macs / (rate["gmac_per_s_at_p50"] * 1e9) * 1e3
    return {"sgemm_rate": rate, "macs_per_pass": macs, "floor_ms": round(floor_ms, 3),
            "plan_p50_over_floor": round(entry["plan_batch1"]["p50_ms"] / floor_ms, 2),
            "forward_p50_over_floor": round(entry["forward_batch1"]["p50_ms"] / floor_ms, 2),
            **({"numpy_plan_p50_over_floor": round(entry["numpy_plan_batch1"]["p50_ms"] / floor_ms, 2)}
               if "numpy_plan_batch1" in entry else {})}


def bench_graph_layers(layout, graph, device, repeats) -> dict:
    """gcn-compact's six graph layers at batch 1: dense A_hat, CSR A_hat, PyG GCNConv."""
    model = build_model("gcn-compact", layout, graph=graph).to(device).eval()
    x = _inputs(1, layout.num_taxels, device)[0]
    dense_adj = model.adjacency

    def dense():
        with torch.inference_mode():
            h = x
            for conv in model.convs:
                h = torch.relu(conv(h, dense_adj))

    def as_used():  # model.node_features: CSR on a CPU with autograd off
        with torch.inference_mode():
            model.node_features(x)

    with torch.inference_mode():
        used = model.propagation_adjacency()
    out = {"dense": _time(dense, repeats, device), "as_used_in_inference": _time(as_used, repeats, device),
           "as_used_layout": str(used.layout).replace("torch.", "")}
    channels = (3,) + MODELS["gcn-compact"].gcn
    pyg = torch.nn.ModuleList(GCNConv(a, b, cached=True) for a, b in zip(channels, channels[1:])).to(device).eval()
    edge_index = graph.edge_index.to(device)

    def message_passing():
        with torch.inference_mode():
            h = x[0]
            for conv in pyg:
                h = torch.relu(conv(h, edge_index))

    out["pyg_gcnconv"] = _time(message_passing, repeats, device)
    return out


def bench_policy(layout, device, repeats) -> dict:
    """GcnPolicy with the shipped checkpoint: predict() and one Simulator tick of 10 ms."""
    try:
        policy = GcnPolicy(str(DEFAULT_CHECKPOINT), layout, device=str(device))
    except (CheckpointError, FileNotFoundError) as error:
        return {"skipped": str(error)}
    rng = np.random.default_rng(0)
    n = layout.num_taxels
    q, tactile = rng.uniform(0.0, 1.0, 16), rng.uniform(0.0, 2.0, 3 * n)
    labels = np.array([1.0, 0.0, 0.0, 1.0, 1.0, 0.0])
    out = {"checkpoint": DEFAULT_CHECKPOINT.name, "model": policy.model.config.name,
           "predict": _time(lambda: policy.predict(q, tactile, labels), repeats, device)}

    builder = DiagramBuilder()
    system = builder.AddSystem(policy)
    for port, value in (("hand.state", np.concatenate([q, np.zeros(16)])), ("hand.tactile", tactile),
                        ("labels", labels)):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), system.GetInputPort(port))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    period = policy.control_period
    tick = [0]

    def advance():
        tick[0] += 1
        simulator.AdvanceTo(tick[0] * period)

    out["simulator_tick"] = _time(advance, repeats, device)
    out["simulator_tick"]["what"] = ("Simulator.AdvanceTo(t + 10 ms) on GcnPolicy fed by constant sources: one "
                                     "periodic update (input ports, finiteness checks, predict, state)")
    return out


# ----------------------------------------------------------------------------- main


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--skip-paper-size", action="store_true",
                        help="skip model-i, model-ii, model-iii (1.4 / 1.4 / 0.7 GB of weights), and so the bound")
    parser.add_argument("--repeats", type=int, default=200, help="forward passes timed per small model")
    parser.add_argument("--paper-repeats", type=int, default=30, help="forward passes timed per paper-sized model")
    parser.add_argument("--train-repeats", type=int, default=20, help="training steps timed per small model")
    parser.add_argument("--paper-train-repeats", type=int, default=3,
                        help="training steps timed per paper-sized model")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch intra-op threads and numpy's BLAS threads (default: theirs)")
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--layout", default="paper-384")
    args = parser.parse_args(argv)
    if args.threads:  # torch's threads and numpy's BLAS threads (NumpyPlan)
        torch.set_num_threads(args.threads)
        set_blas_threads(args.threads)
    device = torch.device(args.device)
    layout = load_layout(args.layout)
    graph = build_graph(layout)
    report = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                          "torch": str(torch.__version__), "threads": torch.get_num_threads(),
                          "device": str(device) + (f" ({torch.cuda.get_device_name(device)})"
                                                   if device.type == "cuda" else ""),
                          "l3_cache": _l3_cache(), "loadavg_1min_start": round(os.getloadavg()[0], 2)},
              "layout": layout.name, "graph": {k: v for k, v in graph.summary().items() if k != "patch_links"},
              "models": {}}
    bandwidth = None
    for name in MODELS:
        cfg = model_config(name, layout.num_taxels)
        counts = count_parameters(cfg)
        entry = {"parameters": counts["total"], "first_fc": counts["first_fc"], "fc_inputs": cfg.head_inputs}
        paper = name in PAPER_SIZE
        if paper and args.skip_paper_size:
            entry["weight_bytes"] = counts["total"] * 4
            entry["forward_batch1"] = entry["training"] = "skipped (--skip-paper-size)"
        else:
            if name == "model-i":
                bandwidth = copy_bandwidth(device)
            entry.update(bench_model(name, layout, graph, device,
                                     args.paper_repeats if paper else args.repeats,
                                     args.paper_train_repeats if paper else args.train_repeats,
                                     train_warmup=1 if paper else 3, warmup=2 if paper else 10,
                                     with_plan=name in ("gcn-compact", "model-i")))
            _free(device)  # one model at a time: the last one's weights and Adam state are gone
        report["models"][name] = entry
        print(f"{name}: {json.dumps(entry.get('forward_batch1'))}", file=sys.stderr, flush=True)
        if name == "gcn-compact":
            report["gcn_compact_compute_floor"] = compute_floor(entry, sgemm_rate(device))

    policy_path = "numpy_plan_batch1" if device.type == "cpu" else "plan_batch1"  # what GcnPolicy runs
    if bandwidth is not None:
        m1 = report["models"]["model-i"]
        bound_ms = m1["weight_bytes"] / (bandwidth["gb_per_s"] * 1e9) * 1e3
        fwd = m1[policy_path]
        report["model_i_bandwidth_bound"] = {
            "memory_bandwidth": bandwidth, "weight_bytes": m1["weight_bytes"], "bound_ms": round(bound_ms, 2),
            "timed_path": policy_path, "model_i_p50_ms": fwd["p50_ms"], "model_i_p99_ms": fwd["p99_ms"],
            "model_i_latency_over_bound": round(fwd["p50_ms"] / bound_ms, 3),
            "model_i_p99_over_bound": round(fwd["p99_ms"] / bound_ms, 3),
            "model_i_min_over_bound": round(fwd["min_ms"] / bound_ms, 3),
            "by_path_p50_over_bound": {path: round(m1[path]["p50_ms"] / bound_ms, 3) for path in
                                       ("forward_batch1", "plan_batch1", "numpy_plan_batch1") if path in m1},
            "with_bandwidth_counting_copied_bytes_once": {
                "bound_ms": round(2 * bound_ms, 2), "p50_over_bound": round(fwd["p50_ms"] / (2 * bound_ms), 3)}}
        if fwd["p50_ms"] < bound_ms:
            report["model_i_bandwidth_bound"]["note"] = (
                "latency below the bound: model-i's weight reads get more bandwidth than the copy (a copy also "
                "reads its destination before writing it, and a last-level cache can keep part of the weights "
                "between passes, see machine.l3_cache), so this bound is not tight here")
    report["gcn_compact_graph_layers_batch1"] = bench_graph_layers(layout, graph, device, args.repeats)
    report["gcn_policy_batch1"] = bench_policy(layout, device, args.repeats)

    compact = report["models"]["gcn-compact"]
    compact_p99 = compact[policy_path]["p99_ms"]
    goals = {"gcn_compact_p99_under_1ms": {
        "goal": f"gcn-compact batch-1 forward p99 < {GOAL_GCN_COMPACT_P99_MS:g} ms, on the path GcnPolicy runs",
        "gcn_compact_p99_path": policy_path, "p99_ms": compact_p99,
        "plain_forward_p99_ms": compact["forward_batch1"]["p99_ms"],
        "torch_plan_p99_ms": compact["plan_batch1"]["p99_ms"],
        "met": bool(compact_p99 < GOAL_GCN_COMPACT_P99_MS)}}
    policy = report["gcn_policy_batch1"]
    if "predict" in policy:
        goals["gcn_compact_p99_under_1ms"]["gcn_policy_predict_p99_ms"] = policy["predict"]["p99_ms"]
        goals["gcn_compact_p99_under_1ms"]["gcn_policy_tick_p99_ms"] = policy["simulator_tick"]["p99_ms"]
    if bandwidth is not None:
        ratio = report["model_i_bandwidth_bound"]["model_i_latency_over_bound"]
        goals["model_i_within_1.15x_of_bandwidth_bound"] = {
            "goal": f"model-i batch-1 p50 latency <= {GOAL_MODEL_I_OVER_BOUND:g} x weight bytes / copy bandwidth",
            "path": policy_path,
            "latency_over_bound": ratio,
            "p99_over_bound": report["model_i_bandwidth_bound"]["model_i_p99_over_bound"],
            "met": bool(ratio <= GOAL_MODEL_I_OVER_BOUND)}
    else:
        goals["model_i_within_1.15x_of_bandwidth_bound"] = {"met": None, "skipped": "--skip-paper-size"}
    report["goals"] = goals
    report["machine"]["loadavg_1min_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
