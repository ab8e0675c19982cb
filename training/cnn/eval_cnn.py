#!/usr/bin/env python3
"""Per-class IoU (argmax vs truth over labelled pixels, thesis Table 7.1 style) of a checkpoint
written by train_cnn.py on exported images, unshifted only.

Usage: eval_cnn.py --checkpoint models/dynamics/cnn.pt --data /tmp/cnn-work/test --scans 70-99
"""

import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import cnn_net  # noqa: E402
import train_cnn  # noqa: E402


def main(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--data", required=True, help="folder written by export_cnn_dataset")
    p.add_argument("--scans", default="70-99", type=train_cnn.parse_range)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    net, info = cnn_net.load_checkpoint(args.checkpoint)
    with open(os.path.join(args.data, "index.json")) as f:
        index = json.load(f)
    images = train_cnn.load_split(args.data, index, info["channels"], args.scans, shifts=False)
    confusion = train_cnn.evaluate(net, images, info, info["num_classes"])
    iou = train_cnn.iou_per_class(confusion)
    print(f"{len(images)} images (scans {args.scans[0]}-{args.scans[1]}): {train_cnn.fmt_iou(iou)}")
    print("confusion (rows truth static/movable/moving, columns predicted):")
    print(confusion)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
