"""Helpers for the rover's vision weights (specs/rover/vision.npz); see README.md for the commands.

    python specs/rover/vision_weights.py init GLOROT.npz OUT.npz
        The starting point of training: nspec's seeded Glorot weights with the first
        1x1 conv's filter 0 set to a red detector, r - g - b (pixels in [0, 1]: the red
        target gives 1, grey ground and blue sky give nothing). From Glorot alone the
        net sits at the mean prediction for many epochs (the target is a few pixels in
        a 32x128 image); with this filter it learns in a few.
    python specs/rover/vision_weights.py pack TRAINED.npz OUT.npz
        The trained weights as float16, compressed (nspec train writes float64; the
        net's held-out RMSE changes by well under 1e-3).
"""

import sys

import numpy as np


def main(argv: list[str]) -> int:
    if len(argv) != 3 or argv[0] not in ("init", "pack"):
        print(__doc__, file=sys.stderr)
        return 2
    what, src, dst = argv
    with np.load(src, allow_pickle=False) as d:
        w = {k: np.asarray(d[k]) for k in d.files}
    if what == "init":
        k = w["layer0.kernel"].copy()  # (1, 1, 3, 3), HWIO (channels_last)
        k[0, 0, :, 0] = [1.0, -1.0, -1.0]
        w["layer0.kernel"] = k
        np.savez(dst, **w)
    else:
        np.savez_compressed(dst, **{k: v.astype(np.float16) for k, v in w.items()})
    print(f"wrote {dst}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
