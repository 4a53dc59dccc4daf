"""Speed of the learned-prior models, printed as JSON.

For every registered model: parameter count (from the config; nothing allocated) and, for the
models that are built, batch-1 forward latency p50/p99 under ``torch.inference_mode()`` (what
the policy runs every 10 ms). For gcn-compact also: the six graph layers alone, dense
(``A_hat @ (X @ W) + b``, as used) and as PyG ``GCNConv`` message passing, and the training
time per batch of 100 (forward, backward, Adam step).

The paper-sized models (model-i, model-ii: 352 M parameters, 1.4 GB; model-iii: 180 M) are
skipped unless ``--include-paper-size``: they need the memory and each forward pass is bound
by memory bandwidth (~60 ms for model-i on a 2-core CPU).

    python benchmarks/models.py [--include-paper-size] [--repeats 200] [--threads K]
                                [--device cpu|cuda] [--layout paper-384]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch

from plant.skin_layout import load_layout
from learned_prior.graph import build_graph
from learned_prior.models import MODELS, build_model, count_parameters, model_config

PAPER_SIZE = ("model-i", "model-ii", "model-iii")


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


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
    s = np.array(samples)
    return {"p50_ms": round(float(np.percentile(s, 50)), 3), "p99_ms": round(float(np.percentile(s, 99)), 3),
            "mean_ms": round(float(s.mean()), 3), "repeats": repeats}


def _inputs(batch, n, device):
    g = torch.Generator().manual_seed(0)
    return (torch.rand(batch, n, 3, generator=g).to(device), torch.rand(batch, 16, generator=g).to(device),
            torch.rand(batch, 6, generator=g).round().to(device))


def bench_forward(name, layout, graph, device, repeats):
    model = build_model(name, layout, graph=graph).to(device).eval()
    x = _inputs(1, layout.num_taxels, device)

    def step():
        with torch.inference_mode():
            model(*x)

    out = _time(step, repeats, device)
    del model
    return out


def bench_graph_layers(layout, graph, device, repeats):
    """The six graph layers of gcn-compact: dense matmul vs PyG GCNConv."""
    from torch_geometric.nn import GCNConv

    model = build_model("gcn-compact", layout, graph=graph).to(device).eval()
    x = _inputs(1, layout.num_taxels, device)[0]
    channels = (3,) + MODELS["gcn-compact"].gcn
    pyg = torch.nn.ModuleList(GCNConv(a, b, cached=True) for a, b in zip(channels, channels[1:])).to(device).eval()
    edge_index = graph.edge_index.to(device)

    def dense():
        with torch.inference_mode():
            model.node_features(x)

    def message_passing():
        with torch.inference_mode():
            h = x[0]
            for conv in pyg:
                h = torch.relu(conv(h, edge_index))

    return {"dense": _time(dense, repeats, device), "pyg_gcnconv": _time(message_passing, repeats, device)}


def bench_training(layout, graph, device, repeats, batch=100):
    model = build_model("gcn-compact", layout, graph=graph).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-5, betas=(0.9, 0.999), eps=1e-8)
    t, j, l = _inputs(batch, layout.num_taxels, device)
    y = torch.rand(batch, 16, device=device)

    def step():
        loss = torch.mean((model.forward_normalized(t, j, l) - y) ** 2)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    out = _time(step, repeats, device, warmup=3)
    out["epoch_of_18410_samples_s"] = round(out["p50_ms"] * np.ceil(18410 / batch) / 1e3, 1)
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--include-paper-size", dest="skip_paper_size", action="store_false",
                        help="also time model-i, model-ii, model-iii (1.4 GB / 0.7 GB of weights)")
    parser.add_argument("--skip-paper-size", dest="skip_paper_size", action="store_true", default=True,
                        help="skip them (the default)")
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--train-repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--layout", default="paper-384")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    layout = load_layout(args.layout)
    graph = build_graph(layout)
    report = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                          "torch": str(torch.__version__), "threads": torch.get_num_threads(),
                          "device": str(device) + (f" ({torch.cuda.get_device_name(device)})"
                                                   if device.type == "cuda" else "")},
              "layout": layout.name, "graph": {k: v for k, v in graph.summary().items() if k != "patch_links"},
              "models": {}}
    for name in MODELS:
        cfg = model_config(name, layout.num_taxels)
        counts = count_parameters(cfg)
        entry = {"parameters": counts["total"], "first_fc": counts["first_fc"], "fc_inputs": cfg.head_inputs,
                 "fp32_megabytes": round(counts["total"] * 4 / 1e6, 1)}
        if args.skip_paper_size and name in PAPER_SIZE:
            entry["forward_batch1"] = "skipped (--include-paper-size to time it)"
        else:
            repeats = args.repeats if name not in PAPER_SIZE else max(10, args.repeats // 10)
            entry["forward_batch1"] = bench_forward(name, layout, graph, device, repeats)
        report["models"][name] = entry
    report["gcn_compact_graph_layers_batch1"] = bench_graph_layers(layout, graph, device, args.repeats)
    report["gcn_compact_training_batch100"] = bench_training(layout, graph, device, args.train_repeats)
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
