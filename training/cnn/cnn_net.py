"""The range-image encoder-decoder of thesis ch. 5.3 / 7.3.1, sized for CPU inference.

Shared by train_cnn.py (training, ONNX export) and cnn_torch_predict.py (the PyTorch side of the
C++ parity test). The network is fully convolutional: trained on width crops, exported for the
full 64 x 2048 image.

Layout (H x W of a 64 x 2048 input):
  stem   conv3x3 C->w1                      64 x 2048
  down1  conv3x3 stride 2 w1->w2            32 x 1024
  down2  conv3x3 stride 2 w2->w3            16 x 512
  down3  conv3x3 stride 2 w3->w4             8 x 256
  bottleneck: conv3x3 dilation (1,2), (2,4), (1,8) w4->w4 (residual sums)
  up3    tconv2x2 stride 2 w4->w3, concat down2, conv3x3 ->w3       16 x 512
  up2    tconv2x2 stride 2 w3->w1, concat down1, conv3x3 ->w1       32 x 1024
  up1    tconv2x2 stride 2 w1->w1, concat stem,  conv1x1 ->w1       64 x 2048
  head   conv1x1 w1->classes, softmax over classes (exported model only)
Every conv is followed by BatchNorm and ReLU (not the head or the transposed convs). The fuse
after the last upsampling is 1x1: a 3x3 conv at full resolution costs ~0.3-0.6 GMAC alone, which
would not fit 100 ms on one core in OpenCV dnn.
"""

import json

import numpy as np
import torch
from torch import nn

CLASS_NAMES = ["static", "movable", "moving"]
IGNORE_LABEL = 3


def conv_bn_relu(c_in, c_out, stride=1, dilation=(1, 1), kernel=3):
    padding = tuple(d * (kernel // 2) for d in dilation)
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=padding, dilation=dilation, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class Up(nn.Module):
    """Transposed-conv upsampling by 2, concat with the skip, one conv."""

    def __init__(self, c_in, c_skip, c_out, fuse_kernel=3):
        super().__init__()
        self.up = nn.ConvTranspose2d(c_in, c_out, 2, stride=2)
        self.fuse = conv_bn_relu(c_out + c_skip, c_out, kernel=fuse_kernel)

    def forward(self, x, skip):
        return self.fuse(torch.cat([self.up(x), skip], dim=1))


class RangeImageNet(nn.Module):
    def __init__(self, in_channels, num_classes=3, widths=(16, 24, 32, 48)):
        super().__init__()
        w1, w2, w3, w4 = widths
        self.stem = conv_bn_relu(in_channels, w1)
        self.down1 = conv_bn_relu(w1, w2, stride=2)
        self.down2 = conv_bn_relu(w2, w3, stride=2)
        self.down3 = conv_bn_relu(w3, w4, stride=2)
        self.dilated = nn.ModuleList(
            [conv_bn_relu(w4, w4, dilation=d) for d in ((1, 2), (2, 4), (1, 8))])
        self.up3 = Up(w4, w3, w3)
        self.up2 = Up(w3, w2, w1)
        self.up1 = Up(w1, w1, w1, fuse_kernel=1)
        self.head = nn.Conv2d(w1, num_classes, 1)

    def forward(self, x):
        """Class scores (logits), N x classes x H x W; H, W multiples of 8."""
        s0 = self.stem(x)
        s1 = self.down1(s0)
        s2 = self.down2(s1)
        b = self.down3(s2)
        for layer in self.dilated:
            b = b + layer(b)
        y = self.up3(b, s2)
        y = self.up2(y, s1)
        y = self.up1(y, s0)
        return self.head(y)


class WithSoftmax(nn.Module):
    """What the ONNX file holds: per-pixel class probabilities."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x):
        return torch.softmax(self.net(x), dim=1)


def count_macs(net, in_channels, height=64, width=2048):
    """Multiply-accumulates of one forward pass (convs and transposed convs)."""
    macs = []

    def hook(module, inputs, output):
        if isinstance(module, nn.Conv2d):
            k = module.kernel_size[0] * module.kernel_size[1]
            macs.append(output.numel() * k * module.in_channels // module.groups)
        elif isinstance(module, nn.ConvTranspose2d):
            k = module.kernel_size[0] * module.kernel_size[1]
            macs.append(inputs[0].numel() * k * module.out_channels)

    handles = [m.register_forward_hook(hook) for m in net.modules()
               if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
    was_training = net.training
    net.eval()
    with torch.no_grad():
        net(torch.zeros(1, in_channels, height, width))
    net.train(was_training)
    for h in handles:
        h.remove()
    return int(sum(macs))


def normalise(planes, info):
    """planes: channels x H x W raw modalities in info['channels'] order -> network input.
    Clip (when given), subtract the mean, divide by the scale; the same as CnnModel::BuildInput."""
    out = np.empty_like(planes, dtype=np.float32)
    clips = info.get("channel_clip_max")
    for c in range(planes.shape[0]):
        v = planes[c].astype(np.float32)
        if clips is not None and clips[c] is not None:
            v = np.minimum(v, np.float32(clips[c]))
        out[c] = (v - np.float32(info["channel_means"][c])) / np.float32(info["channel_scales"][c])
    return out


def select_channels(export_planes, export_channels, channels):
    """The model's channels (by name) out of an exported 5-plane file."""
    return np.stack([export_planes[export_channels.index(c)] for c in channels])


def load_checkpoint(path):
    """(net in eval mode, model info dict) from a checkpoint written by train_cnn.py."""
    ckpt = torch.load(path, map_location="cpu")
    info = ckpt["info"]
    net = RangeImageNet(len(info["channels"]), info["num_classes"], tuple(info["network"]["widths"]))
    net.load_state_dict(ckpt["state_dict"])
    net.eval()
    return net, info


def _finite_or_none(obj):
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    return obj


def write_json(path, obj):
    """Strict JSON (NaN / inf written as null, which nlohmann::json and CnnModel accept)."""
    with open(path, "w") as f:
        json.dump(_finite_or_none(obj), f, indent=1, allow_nan=False)
        f.write("\n")
