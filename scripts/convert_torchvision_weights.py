#!/usr/bin/env python3
"""ImageNet ResNet weights from torchvision -> a file FusionDepth's encoder loader reads.

Run it once with PyTorch and torchvision where the weights can be downloaded (or given as a
downloaded .pth with --weights-file), then point the configs at the output:

    python3 scripts/convert_torchvision_weights.py --layers 18 --out weights/resnet18_imagenet.pt
    fusiondepth train_mono --config configs/kitti_odometry/mono.yaml \
        --set model.depth.weights=weights/resnet18_imagenet.pt --set model.pose.weights=weights/resnet18_imagenet.pt

The file is torch.save of the encoder's state_dict without the classifier (fc.*): the parameter and
buffer names of torchvision's ResNet, which are the names of fusiondepth::nets::ResNetEncoder. The
PoseNet's 6-channel first convolution is made by the loader (the 3-channel kernel repeated and
halved, as Monodepth2 does). Not run in CI (no network, no PyTorch there); the loader is tested on
a file the tests write themselves.
"""
import argparse
import sys

import torch
import torchvision


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--layers", type=int, choices=[18, 34, 50], default=18)
    parser.add_argument("--out", required=True, help="output file for model.*.weights")
    parser.add_argument("--weights-file", help="a torchvision ResNet .pth already downloaded (offline use)")
    args = parser.parse_args()
    name = f"resnet{args.layers}"
    constructor = getattr(torchvision.models, name)
    if args.weights_file:
        model = constructor()
        model.load_state_dict(torch.load(args.weights_file, map_location="cpu"))
    elif hasattr(torchvision.models, "get_model_weights"):  # torchvision >= 0.14
        model = constructor(weights=torchvision.models.get_model_weights(name).IMAGENET1K_V1)
    else:
        model = constructor(pretrained=True)
    state = {k: v.detach().clone() for k, v in model.state_dict().items() if not k.startswith("fc.")}
    torch.save(state, args.out)
    print(f"{args.out}: {len(state)} tensors of {name} (classifier dropped)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
