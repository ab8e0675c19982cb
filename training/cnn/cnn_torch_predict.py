#!/usr/bin/env python3
"""PyTorch side of the C++/PyTorch parity test: runs the checkpoint written by train_cnn.py on
one image exported by export_cnn_dataset (5 planes, index.json channel order) and writes the
softmax probabilities as float32 classes x H x W .npy.

Usage: cnn_torch_predict.py --checkpoint cnn.pt --export-dir DIR --input s070_o0.npy --out p.npy
"""

import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import cnn_net  # noqa: E402


def main(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--export-dir", required=True, help="folder with index.json and the image")
    p.add_argument("--input", required=True, help="image file name inside --export-dir")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    net, info = cnn_net.load_checkpoint(args.checkpoint)
    with open(os.path.join(args.export_dir, "index.json")) as f:
        export_channels = json.load(f)["channels"]
    planes = np.load(os.path.join(args.export_dir, args.input))
    x = cnn_net.normalise(cnn_net.select_channels(planes, export_channels, info["channels"]), info)
    with torch.no_grad():
        probabilities = cnn_net.WithSoftmax(net).eval()(torch.from_numpy(x[None]))[0].numpy()
    np.save(args.out, probabilities.astype(np.float32))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
