"""Does the contact geometry of a grasp add to the evaluator's ranking? Each hand body's
clearance to the observed cloud at theta_g and theta_p, each fingertip's clearance and support (the
share of cloud points near it) and the cloud's centroid in the palm frame, read from a k-d tree;
a small MLP on those features and the shipped evaluator's logit (a residual on it) is trained on
datagen jobs of the train objects (their result grasps and labels), then picks among the executed
candidates of `benchmarks/ranking_headroom.py` (outcomes known; no new physics).

    python benchmarks/contact_features_rerank.py --data D1 --data D3 CAND_DIR [CAND_DIR ...] [--seeds 3]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
import torch
from scipy.spatial import cKDTree

from fpte._validate import as_array
from fpte.errors import ConfigError, ShapeError
from fpte.grasp.frames import matrix_from_rotation_6d
from fpte.robot.hand import HandKinematics
from fpte.robot.robot_model import RobotModel


@dataclass(frozen=True)
class ContactFeatureConfig:
    clip: float = 0.06  # m, clearances beyond it say nothing more
    support_radius: float = 0.015  # m, around a fingertip sphere's surface

    def __post_init__(self) -> None:
        if not (self.clip > 0 and self.support_radius > 0):
            raise ConfigError("ContactFeatureConfig: clip and support_radius must be > 0")


class ContactFeatures:
    """``features(cloud_object [N, 3], grasps [B, 9 + 2H]) -> [B, n_features]`` for one robot's
    hand (the grasp vector of `Grasps.to_vector`)."""

    def __init__(self, robot: RobotModel, config: ContactFeatureConfig | None = None) -> None:
        self.robot = robot
        self.config = config or ContactFeatureConfig()
        self.hand = HandKinematics(robot)
        bodies = np.asarray(robot.collision_spheres.bodies)[self.hand.sphere_index]
        self.body_ids, self.sphere_body = np.unique(bodies, return_inverse=True)  # [Bd], [S]
        self.n_bodies = len(self.body_ids)
        self.n_tips = len(self.hand.tip_sphere_index)

    @cached_property
    def names(self) -> list[str]:
        bodies = [str(b) for b in self.body_ids]
        return (
            [f"clear_g/{b}" for b in bodies]
            + [f"clear_p/{b}" for b in bodies]
            + [f"tip_clear_g/{i}" for i in range(self.n_tips)]
            + [f"tip_support_g/{i}" for i in range(self.n_tips)]
            + ["centroid_palm/x", "centroid_palm/y", "centroid_palm/z"]
        )

    @property
    def n_features(self) -> int:
        return 2 * self.n_bodies + 2 * self.n_tips + 3

    def features(self, cloud_object: npt.ArrayLike, grasps: npt.ArrayLike) -> np.ndarray:
        cloud = as_array(cloud_object, (None, 3), "cloud_object")
        H = self.robot.n_hand
        g = as_array(grasps, (None, 9 + 2 * H), "grasps")
        if len(cloud) == 0:
            raise ShapeError("cloud_object: no points")
        B = len(g)
        c = self.config
        R = matrix_from_rotation_6d(g[:, 3:9])  # [B, 3, 3] palm axes in the object frame
        p = g[:, :3]
        tree = cKDTree(cloud)
        radii = self.hand.sphere_radii
        out = []
        tip_rows = None
        for theta in (g[:, 9 + H :], g[:, 9 : 9 + H]):  # theta_g first, then theta_p
            _, centres = self.hand.forward(theta)  # [B, S, 3] palm frame
            world = np.einsum("bij,bsj->bsi", R, centres) + p[:, None]
            d, _ = tree.query(world.reshape(-1, 3))
            clear = d.reshape(B, -1) - radii[None]
            per_body = np.full((B, self.n_bodies), np.inf)
            for b in range(self.n_bodies):  # each body: its spheres' smallest clearance
                per_body[:, b] = clear[:, self.sphere_body == b].min(axis=1)
            out.append(np.clip(per_body, -c.clip, c.clip))
            if tip_rows is None:
                tip_rows = (world[:, self.hand.tip_sphere_index], clear[:, self.hand.tip_sphere_index])
        assert tip_rows is not None
        tips_world, tips_clear = tip_rows
        out.append(np.clip(tips_clear, -c.clip, c.clip))
        r_support = radii[self.hand.tip_sphere_index] + c.support_radius
        counts = np.stack(
            [
                np.array([len(x) for x in tree.query_ball_point(tips_world[:, i], r_support[i])])
                for i in range(self.n_tips)
            ],
            1,
        )
        out.append(counts / len(cloud))
        centroid = cloud.mean(0)
        out.append(np.einsum("bji,bj->bi", R, centroid[None] - p))  # R^T (c - p)
        return np.concatenate(out, 1).astype(np.float32)


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return np.asarray(np.log(p) - np.log1p(-p))


def dataset_features(path: str, cf: ContactFeatures) -> tuple[np.ndarray, np.ndarray]:
    """([A, 1 + F] the job evaluator's logit and the features of each result grasp, [A] labels)."""
    from fpte.data.dataset import grasp_vectors, open_dataset

    r = open_dataset(path)
    S = r.scenes(["cloud"])
    A = r.attempts(["scene_row", "result_T_object_hand", "result_theta_pre", "target_theta_grasp",
                    "label", "result_score"])  # fmt: skip
    g = grasp_vectors(A["result_T_object_hand"], A["result_theta_pre"], A["target_theta_grasp"])
    F = np.zeros((len(g), cf.n_features), np.float32)
    for i in np.unique(A["scene_row"]):
        m = A["scene_row"] == i
        F[m] = cf.features(S["cloud"][i], g[m])
    return np.concatenate([_logit(A["result_score"])[:, None], F], 1), A["label"].astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", help="ranking_headroom.py output directories (with clouds)")
    ap.add_argument("--data", action="append", required=True, help="datagen job of the train objects")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=20)
    a = ap.parse_args()
    cf = ContactFeatures(RobotModel.lbr4_allegro())
    parts = [dataset_features(d, cf) for d in a.data]
    X = np.concatenate([p[0] for p in parts]).astype(np.float32)
    y = np.concatenate([p[1] for p in parts])
    mu, sd = X.mean(0), X.std(0) + 1e-6
    cands = []
    for d in a.dirs:
        c = np.load(f"{d}/candidates.npz")
        F = np.zeros((len(c["scene"]), cf.n_features), np.float32)
        for i in np.unique(c["scene"]):
            m = c["scene"] == i
            F[m] = cf.features(c["points"][i], c["evaluated"][m])
        cands.append((d, c, np.concatenate([_logit(c["score"])[:, None], F], 1).astype(np.float32)))
    picks: dict[str, list[int]] = {d: [] for d in a.dirs}
    for seed in range(a.seeds):
        torch.manual_seed(seed)
        net = torch.nn.Sequential(
            torch.nn.Linear(X.shape[1], 64), torch.nn.SiLU(), torch.nn.Dropout(0.2),
            torch.nn.Linear(64, 64), torch.nn.SiLU(), torch.nn.Linear(64, 1),
        )  # fmt: skip
        opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=1e-3)
        xt, yt, bt = torch.from_numpy((X - mu) / sd), torch.from_numpy(y), torch.from_numpy(X[:, 0])
        for _ in range(a.epochs):
            net.train()
            for b in torch.randperm(len(xt)).split(256):
                z = bt[b] + net(xt[b])[:, 0]
                loss = torch.nn.functional.binary_cross_entropy_with_logits(z, yt[b])
                opt.zero_grad()
                loss.backward()
                opt.step()
        net.eval()
        for d, c, Xc in cands:
            with torch.no_grad():
                s = Xc[:, 0] + net(torch.from_numpy((Xc - mu) / sd))[:, 0].numpy()
            ok = sum(bool(c["success"][np.flatnonzero(c["scene"] == i)[np.argmax(s[c["scene"] == i])]])
                     for i in np.unique(c["scene"]))  # fmt: skip
            picks[d].append(int(ok))
    for d, c, _ in cands:
        print(f"{d}: FPTE's choice {int(c['success'][c['chosen']].sum())}, contact-feature residual "
              f"{picks[d]} (seeds 0..{a.seeds - 1}), of {len(np.unique(c['scene']))} scenes")  # fmt: skip


if __name__ == "__main__":
    main()
