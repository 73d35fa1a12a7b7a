"""Does the front camera resolve where the rolling ball is? At reset (the ball on its start line), fit the column of
the ball's pixel centroid in the 96 px front image against the ball's lateral position y, over 40 evaluation seeds.

    MUJOCO_GL=egl .venv/bin/python scripts/diag_ball_pixels.py
"""
import numpy as np

import sim


def orange_mask(image: np.ndarray) -> np.ndarray:
    """Pixels of the ball: it is the only strongly orange thing in the scene (the table is brown, the arms grey)."""
    image = image.astype(int)
    return (image[..., 0] - image[..., 2]) > 120


def main(seeds: range = range(100000, 100040)) -> None:
    env = sim.make("rolling_ball", seed=seeds[0])
    ys, cols, sizes = [], [], []
    for seed in seeds:
        obs = env.reset(seed=seed)
        mask = orange_mask(obs.images["front"])
        sizes.append(int(mask.sum()))
        cols.append(float(np.nonzero(mask)[1].mean()))
        ys.append(100 * env.task_state()["ball"][1])
    ys, cols = np.array(ys), np.array(cols)
    slope, offset = np.polyfit(ys, cols, 1)
    residual = float(np.std(cols - np.polyval([slope, offset], ys)))
    print(f"ball pixels per frame: median {int(np.median(sizes))}; centroid column = {slope:.2f} px/cm * y + {offset:.1f} px, "
          f"residual sd {residual:.2f} px ({residual / slope:.2f} cm) over {len(seeds)} seeds")


if __name__ == "__main__":
    main()
