"""The skill-space figure (the paper's Figure 4): a 2-D embedding (t-SNE or PCA) of

- embedded data-set skills (posterior means of held-out windows; yellow in the paper),
- samples from the VAE's prior N(0, I) (blue),
- samples from the skill prior f^-1(g, s_0), g ~ N(0, I), for the same windows' first states
  (green),

plus, as extra groups, many prior samples for each of a few single states (to show that the prior
is state-conditioned and multi-modal). All points are embedded together, so the groups share
one 2-D map.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch


@torch.no_grad()
def skill_space_points(model, obs: np.ndarray, act: np.ndarray, n_points: int, n_states: int,
                       seed: int) -> dict[str, np.ndarray]:
    """The latent points of every group (each (n, latent)) for windows ``obs``/``act``."""
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
    pick = rng.choice(len(obs), size=min(n_points, len(obs)), replace=False)
    o, a = torch.from_numpy(obs[pick]), torch.from_numpy(act[pick])
    mu, _ = model.encode(o, a)
    s0 = o[:, 0]
    groups = {
        "data skills (encoder mean)": mu.numpy(),
        "N(0, I)": torch.randn(len(pick), model.latent_dim, generator=gen).numpy(),
        "skill prior, data states": model.prior.inverse(
            torch.randn(len(pick), model.latent_dim, generator=gen), s0).numpy(),
    }
    per_state = max(n_points // max(n_states, 1) // 2, 20)
    for k in range(min(n_states, len(pick))):
        s = s0[k:k + 1].expand(per_state, -1)
        g = torch.randn(per_state, model.latent_dim, generator=gen)
        groups[f"skill prior, state {k + 1}"] = model.prior.inverse(g, s).numpy()
    return groups


def embed_2d(points: np.ndarray, method: str, seed: int) -> np.ndarray:
    if points.shape[1] <= 2:
        return np.pad(points, ((0, 0), (0, 2 - points.shape[1])))
    if method == "pca":
        from sklearn.decomposition import PCA

        return PCA(n_components=2, random_state=seed).fit_transform(points)
    from sklearn.manifold import TSNE

    perplexity = min(30.0, max(5.0, (len(points) - 1) / 4))
    return TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed,
                max_iter=500).fit_transform(points)


COLOURS = {
    "N(0, I)": "tab:blue",
    "data skills (encoder mean)": "gold",
    "skill prior, data states": "tab:green",
}
STATE_COLOURS = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:cyan", "black")


def plot_skill_space(groups: dict[str, np.ndarray], path: str | Path, method: str = "tsne",
                     seed: int = 0, title: str = "") -> Path:
    """Embed every group together and save the scatter plot as PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(groups)
    stacked = np.concatenate([groups[n] for n in names])
    xy = embed_2d(stacked, method, seed)
    fig, ax = plt.subplots(figsize=(6.4, 5.6), dpi=120)
    i, k = 0, 0
    for name in names:
        n = len(groups[name])
        pts = xy[i:i + n]
        i += n
        if name in COLOURS:
            ax.scatter(pts[:, 0], pts[:, 1], s=6, alpha=0.45, c=COLOURS[name], label=name,
                       edgecolors="none")
        else:
            ax.scatter(pts[:, 0], pts[:, 1], s=14, alpha=0.9, marker="x",
                       c=STATE_COLOURS[k % len(STATE_COLOURS)], label=name, linewidths=0.8)
            k += 1
    label = "t-SNE" if method == "tsne" else "PCA"
    ax.set_xlabel(f"{label} 1")
    ax.set_ylabel(f"{label} 2")
    ax.set_title(title or f"Skill space ({label} of the {stacked.shape[1]}-D latent)")
    ax.legend(loc="best", fontsize=7, markerscale=2, framealpha=0.8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
