"""Regenerate the small arrays the example specs load: python specs/examples/data/make_data.py"""

from pathlib import Path

import numpy as np

here = Path(__file__).parent
rng = np.random.default_rng(0)

enc = rng.normal(size=(30, 2))
np.save(here / "encoders_30x2.npy", enc / np.linalg.norm(enc, axis=1, keepdims=True))

pts = rng.uniform(-1, 1, size=(600, 2))
np.savez(here / "points.npz", eval_points=pts[np.linalg.norm(pts, axis=1) <= 1],
         intercepts=rng.uniform(-0.9, 0.5, size=50))

angle = np.pi / 6
np.savez(here / "transforms.npz", rotate=np.array([[np.cos(angle), -np.sin(angle)],
                                                   [np.sin(angle), np.cos(angle)]]))

# rover_sketch.yaml's vision stack on two 16x16 cameras (input 16x32x3), channels_last.
shapes = {"layer0.kernel": (1, 1, 3, 3), "layer1.kernel": (4, 4, 3, 8),
          "layer4.kernel": (168, 32), "layer5.kernel": (32, 2)}
np.savez(here / "vision_small.npz",
         **{k: rng.normal(scale=np.sqrt(2 / np.prod(s[:-1])), size=s) for k, s in shapes.items()})
