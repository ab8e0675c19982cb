#!/usr/bin/env python3
"""Trains the range-image CNN (thesis ch. 5.3-5.4, 7.3.1, 7.4.2) on the images written by
export_cnn_dataset and writes the model for the C++ side: `cnn.onnx` (opset 11, fixed input
1 x C x 64 x 2048, output 1 x 3 x 64 x 2048 softmax probabilities), `cnn.json` (channels, clip,
means, scales, classes, image) and the PyTorch checkpoint `cnn.pt` (the parity test runs it).

Data: scans of the exported folder are split by scan index: --train-scans (default 0-59, all
origin shifts) and --val-scans (default 60-69, unshifted images only, held-in validation from the
training split). Scans 70-99 of kitti-tracking-0000 are the held-out test set: never export them
for training.

Training: crops of --crop-width columns placed around the labelled (camera-view) columns with a
random horizontal roll modulo the image width (ch. 7.4.2), horizontal flip, and the image-level
augmentations of ch. 5.4.2 (rotate, scale, translate, crop, skew; at least one chosen) with
nearest-neighbour resampling. Loss: cross entropy with reciprocal-class-frequency weights
(normalised, ratio clipped) and ignore_index 3.

Usage: train_cnn.py --data /tmp/cnn-work/train --out /tmp/cnn-work/model [--smoke]
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import torch
from torch import nn

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import cnn_net  # noqa: E402

DEFAULT_CHANNELS = "range_diff,intensity,height,precomp_motion"


def parse_range(text):
    lo, _, hi = text.partition("-")
    return int(lo), int(hi or lo)


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="folder written by export_cnn_dataset")
    p.add_argument("--out", required=True, help="output folder (cnn.onnx, cnn.json, cnn.pt, log)")
    p.add_argument("--channels", default=DEFAULT_CHANNELS)
    p.add_argument("--train-scans", default="0-59", type=parse_range)
    p.add_argument("--val-scans", default="60-69", type=parse_range)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--crop-width", type=int, default=384)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--widths", default="16,24,32,48")
    p.add_argument("--max-weight-ratio", type=float, default=50.0,
                   help="clip of the class weights relative to the smallest")
    p.add_argument("--clip-range-diff", type=float, default=100.0,
                   help="upper clamp of range_diff [m^2] before normalisation (heavy tail)")
    p.add_argument("--augment-prob", type=float, default=0.8,
                   help="share of samples that get the ch. 5.4.2 image augmentations")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--smoke", action="store_true",
                   help="a few steps on whatever scans the folder holds (CI)")
    args = p.parse_args(argv)
    if args.smoke:
        args.epochs, args.batch, args.crop_width = 1, 2, 256
    return args


# ---------------------------------------------------------------------------------------------
# Data

class Images:
    """The exported images of a split in memory: raw planes (model channels) and labels."""

    def __init__(self, planes, labels, names):
        self.planes = planes  # N x C x H x W float32, raw (not normalised)
        self.labels = labels  # N x H x W uint8
        self.names = names

    def __len__(self):
        return len(self.names)


def load_split(folder, index, channels, scan_range, shifts):
    export_channels = index["channels"]
    chosen = [s for s in index["samples"]
              if scan_range[0] <= s["scan"] <= scan_range[1] and (shifts or s["origin_shift"] == 0)]
    planes, labels = [], []
    for s in chosen:
        x = np.load(os.path.join(folder, s["input"]))
        planes.append(cnn_net.select_channels(x, export_channels, channels))
        labels.append(np.load(os.path.join(folder, s["label"])))
    if not chosen:
        raise SystemExit(f"no exported images for scans {scan_range[0]}-{scan_range[1]} in {folder}")
    return Images(np.stack(planes).astype(np.float32), np.stack(labels), [s["input"] for s in chosen])


def channel_stats(images, clips):
    """Per channel mean and std over all pixels (empty ones as 0) after the clamp."""
    means, scales = [], []
    for c in range(images.planes.shape[1]):
        v = images.planes[:, c].astype(np.float64)
        if clips[c] is not None:
            v = np.minimum(v, clips[c])
        means.append(float(v.mean()))
        scales.append(float(max(v.std(), 1e-6)))
    return means, scales


def class_weights(labels, num_classes, max_ratio):
    """Reciprocal class frequency over labelled pixels, ratio to the smallest clipped at
    max_ratio, normalised to mean 1 over the classes."""
    counts = np.bincount(labels.ravel(), minlength=cnn_net.IGNORE_LABEL + 1)[:num_classes].astype(np.float64)
    freq = counts / max(counts.sum(), 1.0)
    w = 1.0 / np.maximum(freq, 1e-6)
    w = np.minimum(w / w.min(), max_ratio)
    return (w / w.mean()).tolist(), counts.astype(int).tolist()


# ---------------------------------------------------------------------------------------------
# Augmentation (raw planes; empty = 0, outside the source = empty and ignored)

def labelled_columns(label):
    cols = np.nonzero((label != cnn_net.IGNORE_LABEL).any(axis=0))[0]
    return (int(cols.min()), int(cols.max())) if cols.size else (0, label.shape[1] - 1)


def roll_crop(planes, label, crop_width, rng):
    """A crop_width window with wrap-around (horizontal roll modulo the width, ch. 7.4.2) placed
    over the labelled (camera-view) columns, jittered by up to an eighth of its width."""
    width = label.shape[1]
    lo, hi = labelled_columns(label)
    first = min(lo, hi - crop_width + 1) - crop_width // 8
    last = max(lo, hi - crop_width + 1) + crop_width // 8
    cols = (int(rng.integers(first, last + 1)) + np.arange(crop_width)) % width
    return planes[:, :, cols], label[:, cols]


def affine_matrix(height, width, rng):
    """ch. 5.4.2: each augmentation with its probability, at least one; returns the 2x3 map from
    output pixel (x, y, 1) to source pixel, about the image centre."""
    chosen = {
        "rotate": rng.random() < 0.4, "scale": rng.random() < 0.4, "translate": rng.random() < 0.2,
        "crop": rng.random() < 0.4, "skew": rng.random() < 0.3,
    }
    if not any(chosen.values()):
        chosen[list(chosen)[rng.integers(len(chosen))]] = True
    m = np.eye(3)  # output -> source, centred coordinates
    if chosen["rotate"]:
        a = math.radians(rng.uniform(-2.0, 2.0))
        m = m @ np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    if chosen["scale"]:  # the content shrinks by s in [0.8, 1): source = output / s
        s = rng.uniform(0.8, 1.0)
        m = m @ np.diag([1 / s, 1 / s, 1])
    if chosen["crop"]:  # a window of f in [0.8, 0.9] of the image enlarged to the full size
        f = rng.uniform(0.8, 0.9)
        m = m @ np.diag([f, f, 1])
    if chosen["skew"]:
        k = rng.uniform(0.025, 0.05) * (1 if rng.random() < 0.5 else -1)
        m = m @ np.array([[1, k, 0], [0, 1, 0], [0, 0, 1]])
    if chosen["translate"]:
        m = m @ np.array([[1, 0, rng.uniform(-50, 50)], [0, 1, rng.uniform(-5, 5)], [0, 0, 1]])
    centre = np.array([[1, 0, (width - 1) / 2], [0, 1, (height - 1) / 2], [0, 0, 1]])
    return (centre @ m @ np.linalg.inv(centre))[:2]


def warp_nearest(planes, label, m):
    c, h, w = planes.shape
    ys, xs = np.mgrid[0:h, 0:w]
    src_x = np.rint(m[0, 0] * xs + m[0, 1] * ys + m[0, 2]).astype(np.int64)
    src_y = np.rint(m[1, 0] * xs + m[1, 1] * ys + m[1, 2]).astype(np.int64)
    inside = (src_x >= 0) & (src_x < w) & (src_y >= 0) & (src_y < h)
    sx, sy = np.clip(src_x, 0, w - 1), np.clip(src_y, 0, h - 1)
    out_planes = np.where(inside[None], planes[:, sy, sx], 0.0).astype(np.float32)
    out_label = np.where(inside, label[sy, sx], cnn_net.IGNORE_LABEL).astype(np.uint8)
    return out_planes, out_label


def augmented_sample(images, i, crop_width, augment_prob, rng):
    planes, label = roll_crop(images.planes[i], images.labels[i], crop_width, rng)
    if rng.random() < 0.5:  # ch. 7.4.2 horizontal flip
        planes, label = planes[:, :, ::-1], label[:, ::-1]
    if rng.random() < augment_prob:
        planes, label = warp_nearest(planes, label, affine_matrix(label.shape[0], label.shape[1], rng))
    return np.ascontiguousarray(planes), np.ascontiguousarray(label)


# ---------------------------------------------------------------------------------------------
# Training and evaluation

def iou_per_class(confusion):
    tp = np.diag(confusion).astype(np.float64)
    union = confusion.sum(0) + confusion.sum(1) - tp
    return np.where(union > 0, tp / np.maximum(union, 1), np.nan)


def evaluate(net, images, info, num_classes):
    """Confusion matrix (truth x argmax) over labelled pixels of full images."""
    confusion = np.zeros((num_classes, num_classes), np.int64)
    net.eval()
    with torch.no_grad():
        for i in range(len(images)):
            x = torch.from_numpy(cnn_net.normalise(images.planes[i], info)[None])
            pred = net(x).argmax(1)[0].numpy()
            y = images.labels[i]
            keep = y != cnn_net.IGNORE_LABEL
            confusion += np.bincount(y[keep].astype(np.int64) * num_classes + pred[keep],
                                     minlength=num_classes * num_classes).reshape(num_classes, num_classes)
    net.train()
    return confusion


def train_confusion_update(confusion, logits, labels, num_classes):
    pred = logits.argmax(1).numpy().ravel()
    y = labels.numpy().ravel()
    keep = y != cnn_net.IGNORE_LABEL
    confusion += np.bincount(y[keep] * num_classes + pred[keep],
                             minlength=num_classes * num_classes).reshape(num_classes, num_classes)


def fmt_iou(iou):
    return " ".join(f"{n}={v:.3f}" for n, v in zip(cnn_net.CLASS_NAMES, iou)) + f" mean={np.nanmean(iou):.3f}"


def export_onnx(net, info, path):
    model = cnn_net.WithSoftmax(net).eval()
    dummy = torch.zeros(1, len(info["channels"]), info["image"]["height"], info["image"]["width"])
    torch.onnx.export(model, dummy, path, opset_version=11, input_names=["input"],
                      output_names=["probabilities"], do_constant_folding=True)


def main(argv):
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    os.makedirs(args.out, exist_ok=True)
    log_file = open(os.path.join(args.out, "train_log.txt"), "w")

    def log(msg):
        print(msg, flush=True)
        log_file.write(msg + "\n")
        log_file.flush()

    with open(os.path.join(args.data, "index.json")) as f:
        index = json.load(f)
    channels = args.channels.split(",")
    num_classes = len(cnn_net.CLASS_NAMES)
    if args.smoke:
        scans = [s["scan"] for s in index["samples"]]
        args.train_scans = args.val_scans = (min(scans), max(scans))
    t_start = time.time()
    train = load_split(args.data, index, channels, args.train_scans, shifts=True)
    val = load_split(args.data, index, channels, args.val_scans, shifts=False)
    clips = [args.clip_range_diff if c == "range_diff" else None for c in channels]
    means, scales = channel_stats(train, clips)
    weights, counts = class_weights(train.labels, num_classes, args.max_weight_ratio)
    widths = tuple(int(w) for w in args.widths.split(","))
    info = {
        "format": "mapserver-cnn-1",
        "channels": channels,
        "channel_clip_max": clips,
        "channel_means": means,
        "channel_scales": scales,
        "num_classes": num_classes,
        "classes": cnn_net.CLASS_NAMES,
        "image": index["image"],
        "input": "input", "output": "probabilities (softmax over classes, 1 x classes x H x W)",
        "network": {"widths": list(widths)},
    }
    log(f"data {args.data}: {len(train)} train images (scans {args.train_scans[0]}-{args.train_scans[1]}), "
        f"{len(val)} val images (scans {args.val_scans[0]}-{args.val_scans[1]}); channels {channels}")
    log(f"labelled train pixels per class {counts}, loss weights {[round(w, 3) for w in weights]}")

    net = cnn_net.RangeImageNet(len(channels), num_classes, widths)
    macs = cnn_net.count_macs(net, len(channels), index["image"]["height"], index["image"]["width"])
    params = sum(p.numel() for p in net.parameters())
    info["network"].update({"macs_per_image": macs, "parameters": params})
    log(f"network widths {widths}: {params} parameters, {macs / 1e9:.3f} GMAC per "
        f"{index['image']['height']}x{index['image']['width']} image")

    steps_per_epoch = max(1, len(train) // args.batch)
    if args.smoke:
        steps_per_epoch = 3
    total_steps = steps_per_epoch * args.epochs
    optimiser = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=args.lr, total_steps=total_steps,
                                                   pct_start=0.15)
    loss_fn = nn.CrossEntropyLoss(weight=torch.tensor(weights, dtype=torch.float32),
                                  ignore_index=cnn_net.IGNORE_LABEL)
    history = []
    for epoch in range(args.epochs):
        t0 = time.time()
        order = rng.permutation(len(train))
        confusion = np.zeros((num_classes, num_classes), np.int64)
        losses = []
        for step in range(steps_per_epoch):
            batch = [augmented_sample(train, int(order[(step * args.batch + b) % len(train)]),
                                      args.crop_width, args.augment_prob, rng) for b in range(args.batch)]
            x = torch.from_numpy(np.stack([cnn_net.normalise(p, info) for p, _ in batch]))
            y = torch.from_numpy(np.stack([lab for _, lab in batch]).astype(np.int64))
            logits = net(x)
            loss = loss_fn(logits, y)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            losses.append(float(loss))
            train_confusion_update(confusion, logits.detach(), y, num_classes)
        val_iou = iou_per_class(evaluate(net, val, info, num_classes))
        train_iou = iou_per_class(confusion)
        entry = {"epoch": epoch + 1, "loss": float(np.mean(losses)), "train_iou": train_iou.tolist(),
                 "val_iou": val_iou.tolist(), "epoch_s": time.time() - t0}
        history.append(entry)
        log(f"epoch {epoch + 1:2d}/{args.epochs} loss {entry['loss']:.4f} | train {fmt_iou(train_iou)} | "
            f"val {fmt_iou(val_iou)} | {entry['epoch_s']:.1f} s")

    wall_s = time.time() - t_start
    final_val = iou_per_class(evaluate(net, val, info, num_classes))
    info["training"] = {
        "data": index.get("source"), "train_scans": list(args.train_scans), "val_scans": list(args.val_scans),
        "origin_shifts": index.get("origin_shifts"), "epochs": args.epochs, "batch": args.batch,
        "crop_width": args.crop_width, "lr": args.lr, "seed": args.seed, "threads": args.threads,
        "loss_weights": weights, "labelled_train_pixels": counts, "wall_s": wall_s,
        "val_iou": dict(zip(cnn_net.CLASS_NAMES, final_val.tolist())), "val_mean_iou": float(np.nanmean(final_val)),
        "smoke": args.smoke, "torch": torch.__version__,
    }
    torch.save({"state_dict": net.state_dict(), "info": info}, os.path.join(args.out, "cnn.pt"))
    export_onnx(net, info, os.path.join(args.out, "cnn.onnx"))
    cnn_net.write_json(os.path.join(args.out, "cnn.json"), info)
    cnn_net.write_json(os.path.join(args.out, "history.json"), history)
    log(f"done in {wall_s:.1f} s: val {fmt_iou(final_val)}; wrote {args.out}/cnn.onnx, cnn.json, cnn.pt")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
