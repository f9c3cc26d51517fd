#!/usr/bin/env python3
"""PyTorch reference for the pushsense trainer (not run in CI).

  fixture OUT.json   writes a small fixed LSTM model (nn.LSTM + nn.Linear), inputs, targets, the
                     MSE loss and PyTorch's gradients of every parameter, in float64, for both
                     readouts (last step = window mode, every step = streaming mode). The
                     trainer's test `pytorch_gradients` compares its own gradients against it.
  bench --data DIR   training throughput of the same architecture as `trainer`'s benchmark
                     (window mode: 100-sample windows of the dataset's dc_current_a and
                     dc_voltage_v, label = mean label_n; z-scored; batch 64; hidden 80;
                     2 layers; Adam), one epoch, samples per second.

Requires torch and numpy (`pip install torch numpy`).
"""
import argparse
import json
import os
import time

import numpy as np
import torch


class Net(torch.nn.Module):
    def __init__(self, inputs, hidden, layers, outputs):
        super().__init__()
        self.lstm = torch.nn.LSTM(inputs, hidden, layers, batch_first=True)
        self.head = torch.nn.Linear(hidden, outputs)

    def forward(self, x, every_step):
        h, _ = self.lstm(x)
        return self.head(h if every_step else h[:, -1, :])


def tolist(t):
    return t.detach().reshape(-1).tolist()


def fixture(out):
    torch.manual_seed(2024)
    inputs, hidden, layers, outputs, batch, steps = 3, 6, 2, 2, 4, 9
    cases = []
    for every_step in (False, True):
        net = Net(inputs, hidden, layers, outputs).double()
        x = torch.randn(batch, steps, inputs, dtype=torch.float64)
        y_shape = (batch, steps, outputs) if every_step else (batch, outputs)
        target = torch.randn(*y_shape, dtype=torch.float64)
        loss = torch.nn.functional.mse_loss(net(x, every_step), target)
        net.zero_grad()
        loss.backward()
        layer_params = []
        for l in range(layers):
            entry = {}
            for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
                p = getattr(net.lstm, f"{name}_l{l}")
                entry[name] = tolist(p)
                entry[name + "_grad"] = tolist(p.grad)
            layer_params.append(entry)
        cases.append({
            "readout": "all_steps" if every_step else "last_step",
            "inputs": inputs, "hidden": hidden, "layers": layers, "outputs": outputs,
            "batch": batch, "steps": steps,
            # x and target are batch-first, C order: x[b][t][j], target[b][t][o] or [b][o].
            "x": tolist(x), "target": tolist(target), "loss": loss.item(),
            "lstm": layer_params,
            "head_weight": tolist(net.head.weight), "head_weight_grad": tolist(net.head.weight.grad),
            "head_bias": tolist(net.head.bias), "head_bias_grad": tolist(net.head.bias.grad),
        })
    doc = {"generator": f"trainer/scripts/pytorch_reference.py fixture (torch {torch.__version__})",
           "cases": cases}
    tmp = out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(doc, f)
        f.write("\n")
    os.replace(tmp, out)
    print(f"wrote {out}")


def bench(data, batch, hidden, layers, window, threads, max_windows):
    torch.set_num_threads(threads)
    manifest = json.load(open(os.path.join(data, "manifest.json")))
    names = [c["name"] for c in manifest["arrays"][0]["channels"]]
    truth_names = [c["name"] for c in manifest["arrays"][1]["channels"]]
    inputs = np.load(os.path.join(data, "inputs.npy"))
    truth = np.load(os.path.join(data, "truth.npy"))
    cols = [names.index("dc_current_a"), names.index("dc_voltage_v")]
    x = inputs[:, :, cols]
    y = truth[:, :, truth_names.index("label_n")]
    runs, samples = x.shape[0], x.shape[1]
    w = samples // window
    x = x[:, : w * window].reshape(runs * w, window, len(cols))
    y = y[:, : w * window].reshape(runs * w, window).mean(axis=1, keepdims=True)
    x = (x - x.mean(axis=(0, 1))) / x.std(axis=(0, 1))
    y = (y - y.mean()) / y.std()
    if max_windows:
        x, y = x[:max_windows], y[:max_windows]
    x = torch.tensor(x, dtype=torch.float32)
    y = torch.tensor(y, dtype=torch.float32)
    torch.manual_seed(0)
    net = Net(len(cols), hidden, layers, 1)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    perm = torch.randperm(len(x))
    n_batches = len(x) // batch
    start = time.perf_counter()
    for k in range(n_batches):
        idx = perm[k * batch:(k + 1) * batch]
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(net(x[idx], False), y[idx])
        loss.backward()
        opt.step()
    elapsed = time.perf_counter() - start
    samples_done = n_batches * batch * window
    print(json.dumps({
        "framework": f"torch {torch.__version__}", "threads": threads, "batch": batch,
        "hidden": hidden, "layers": layers, "sequence": window, "steps": n_batches,
        "seconds": elapsed, "ms_per_step": 1000 * elapsed / n_batches,
        "samples_per_s": samples_done / elapsed, "final_loss": loss.item(),
    }))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fixture")
    f.add_argument("out")
    b = sub.add_parser("bench")
    b.add_argument("--data", required=True)
    b.add_argument("--batch", type=int, default=64)
    b.add_argument("--hidden", type=int, default=80)
    b.add_argument("--layers", type=int, default=2)
    b.add_argument("--window", type=int, default=100)
    b.add_argument("--threads", type=int, default=2)
    b.add_argument("--max-windows", type=int, default=0)
    a = ap.parse_args()
    if a.cmd == "fixture":
        fixture(a.out)
    else:
        bench(a.data, a.batch, a.hidden, a.layers, a.window, a.threads, a.max_windows)


if __name__ == "__main__":
    main()
