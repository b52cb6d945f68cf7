"""The learned predictor: an interaction network over the four pucks, linear in an episode latent.

For a window (:class:`agents.curiosity.windows.Windows`) the predictor gives the window's end
state as a mean prediction that is linear in a latent vector z of the episode:

    y = b(x) + G(x) z + noise,      noise ~ N(0, sigma^2 I)

y [16] is the window's end, per puck ``(pos_end - pos - vel * tau) / 0.1 m`` and
``(vel_end - vel) / 0.5 m/s`` (tau the window's duration: what coasting would not explain),
x the window's start state, cursor and held puck. z holds ``mass_latent`` values per puck
and ``force_latent`` per pair (D_z = 20 at the defaults), which the network never sees
directly: within an episode they are inferred from the windows seen so far by Bayesian
linear regression (:func:`posterior`), the prior N(0, I / lambda); across episodes the
network's weights are trained so that the latent fitted to an episode's earlier actions
predicts its later ones (:func:`sequential_loss`). The masses and forces are the hidden
causes the latent can stand for; nothing tells the network so.

b and G come from one interaction network: per ordered pair (i, j) an edge MLP of their
relative position, distance, relative velocity and held flags gives e_ij; per puck a node
MLP of its state, held flag and the cursor's offsets (held puck only) and the sum of its
edges gives h_i. b_i is a zero-initialised linear read-out of h_i (at initialisation the
prediction is coasting); puck i's block of G for puck k's mass latent reads h_i (k = i) or
(h_i, e_ik); for pair q's force latent it reads (h_i, e_i,partner) when i is in q, else 0.
With ``gate`` (the default) each block is scaled by :func:`interaction_gates`: how much the
window can show of that mass or force at all (force envelope, contact chance, holding).

Architecture by measurement: docs/curiosity.md.
"""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax.training import train_state

from agents.curiosity.windows import Windows
from physim.physics.state import N_PUCKS

PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
RADIUS = 0.25  # m, the pucks' (physim.WorldConfig().radius)
POS_SCALE, VEL_SCALE = 0.1, 0.5  # m and m/s: the units of y
OUT = N_PUCKS * 4  # 16 outputs per window


def _mlp(x, width, layers=2):
    for _ in range(layers):
        x = nn.relu(nn.Dense(width)(x))
    return x


class WindowNet(nn.Module):
    """Windows [...] -> (b float32 [..., 16], G float32 [..., 16, D_z]) (module docstring)."""

    hidden: int = 32
    mass_latent: int = 2
    force_latent: int = 2
    tau: float = 10 / 60  # the window's duration, s
    gate: bool = True

    @nn.compact
    def __call__(self, w: Windows):
        pos, vel = w.start[..., :2], w.start[..., 2:]                      # [..., 4, 2]
        held = jax.nn.one_hot(w.held - 1, N_PUCKS)                          # [..., 4]
        centre = jnp.asarray([3.0, 2.0], jnp.float32)
        off = (w.cursor[..., None, :, :] - pos[..., :, None, :]) * held[..., None, None]
        node = jnp.concatenate([(pos - centre) / centre, vel / 2.0, held[..., None],
                                jnp.reshape(off, off.shape[:-2] + (6,))], -1)  # [..., 4, 11]
        dpos = pos[..., None, :, :] - pos[..., :, None, :]                 # [..., i, j, 2]
        dist = jnp.sqrt(jnp.sum(dpos ** 2, -1, keepdims=True) + 1e-6)
        dvel = vel[..., None, :, :] - vel[..., :, None, :]
        hi = jnp.broadcast_to(held[..., :, None, None], dist.shape)
        hj = jnp.broadcast_to(held[..., None, :, None], dist.shape)
        edge_in = jnp.concatenate([dpos / 2.0, dist / 2.0, 0.2 / (dist + 0.1), dvel / 2.0,
                                   hi, hj], -1)                              # [..., 4, 4, 9]
        off_diag = 1.0 - jnp.eye(N_PUCKS, dtype=jnp.float32)[..., None]
        e = _mlp(edge_in, self.hidden) * off_diag                           # [..., 4, 4, H]
        pair_gate, self_gate = interaction_gates(w, self.tau) if self.gate else (
            jnp.ones(dist.shape[:-1], jnp.float32), jnp.ones(held.shape, jnp.float32))
        h = _mlp(jnp.concatenate([node, jnp.sum(e, -2)], -1), self.hidden)  # [..., 4, H]
        b = nn.Dense(4, kernel_init=nn.initializers.zeros, name="b")(h)      # [..., 4, 4]
        dm, df = self.mass_latent, self.force_latent
        h_i = jnp.broadcast_to(h[..., :, None, :], e.shape)
        he = jnp.concatenate([h_i, e], -1)                                   # [..., i, j, 2H]
        own = nn.Dense(4 * dm, name="mass_own")(h)                           # [..., 4, 4dm]
        other = nn.Dense(4 * dm, name="mass_other")(he)                      # [..., i, k, 4dm]
        eye = jnp.eye(N_PUCKS, dtype=bool)[..., None]
        g_mass = jnp.where(eye, (own * self_gate[..., None])[..., :, None, :],
                           other * pair_gate[..., None])                     # [..., i, k, 4dm]
        g_mass = jnp.reshape(g_mass, g_mass.shape[:-1] + (4, dm))            # [..., i, k, 4, dm]
        g_mass = jnp.moveaxis(g_mass, -2, -4)                                # [..., i, 4, k, dm]
        pair = nn.Dense(4 * df, name="force")(he) * pair_gate[..., None]     # [..., i, j, 4df]
        pair = jnp.reshape(pair, pair.shape[:-1] + (4, df))                  # [..., i, j, 4, df]
        blocks = []
        for j, k in PAIRS:
            col = jnp.zeros(pair.shape[:-4] + (N_PUCKS, 4, df), jnp.float32)
            col = col.at[..., j, :, :].set(pair[..., j, k, :, :])
            col = col.at[..., k, :, :].set(pair[..., k, j, :, :])
            blocks.append(col)                                               # [..., i, 4, df]
        g_force = jnp.stack(blocks, -2)                                      # [..., i, 4, 6, df]
        lead = g_mass.shape[:-4]
        g = jnp.concatenate([jnp.reshape(g_mass, lead + (N_PUCKS, 4, N_PUCKS * dm)),
                             jnp.reshape(g_force, lead + (N_PUCKS, 4, len(PAIRS) * df))], -1)
        return jnp.reshape(b, lead + (OUT,)), jnp.reshape(g, lead + (OUT, g.shape[-1]))


def interaction_gates(w: Windows, tau: float):
    """How much the hidden properties can show in a window, from its start alone: (pair
    gate [..., 4, 4], self gate [..., 4]), each in [0, 1]. A pair's gate is the larger of
    its inverse-square force envelope, min(1, (2 r)^2 / d^2), and its contact chance,
    exp(-max(0, d - 2 r - reach_i - reach_j) / 0.1 m), where a puck's reach is how far it
    can get in the window (speed x tau, plus the cursor's distance for the held puck); a
    puck's own gate is 1 if it is held, else its largest pair gate. A resting puck far from
    the others, not held, gets gates near 0: its window says almost nothing about any mass
    or force, and its latent columns of G are scaled by these gates."""
    pos, vel = w.start[..., :2], w.start[..., 2:]
    held = jax.nn.one_hot(w.held - 1, N_PUCKS)                              # [..., 4]
    diam = 2 * RADIUS
    d = jnp.sqrt(jnp.sum((pos[..., None, :, :] - pos[..., :, None, :]) ** 2, -1) + 1e-6)
    cursor_reach = jnp.sqrt(jnp.sum((w.cursor[..., -1:, :] - pos) ** 2, -1)) * held
    reach = jnp.sqrt(jnp.sum(vel ** 2, -1)) * tau + cursor_reach            # [..., 4]
    gap = jnp.maximum(d - diam - reach[..., :, None] - reach[..., None, :], 0.0)
    pair = jnp.maximum(jnp.minimum(1.0, diam ** 2 / d ** 2), jnp.exp(-gap / 0.1))
    pair = pair * (1.0 - jnp.eye(N_PUCKS, dtype=jnp.float32))
    return pair, jnp.maximum(held, jnp.max(pair, -1))


def targets(w: Windows, tau: float) -> jax.Array:
    """y float32 [..., 16] of windows [...] lasting ``tau`` seconds (module docstring)."""
    pos, vel = w.start[..., :2], w.start[..., 2:]
    dpos = (w.end[..., :2] - pos - vel * tau) / POS_SCALE
    dvel = (w.end[..., 2:] - vel) / VEL_SCALE
    y = jnp.concatenate([dpos, dvel], -1)                                    # [..., 4, 4]
    return jnp.reshape(y, y.shape[:-2] + (OUT,))


def end_state(w: Windows, y, tau: float) -> jax.Array:
    """The inverse of :func:`targets`: the end state [..., 4, 4] that y [..., 16] stands for."""
    pos, vel = w.start[..., :2], w.start[..., 2:]
    y = jnp.reshape(y, y.shape[:-1] + (N_PUCKS, 4))
    return jnp.concatenate([pos + vel * tau + y[..., :2] * POS_SCALE,
                            vel + y[..., 2:] * VEL_SCALE], -1)


def residuals(net: WindowNet, params, w: Windows, tau: float):
    """(r = y - b [..., 16], G [..., 16, D_z]) of windows [...] under ``params``."""
    b, g = net.apply(params, w)
    return targets(w, tau) - b, g


def window_stats(g, r, mask, noise_var: float):
    """The windows' evidence about z: (sum over windows of G^T G / sigma^2 [..., D, D],
    sum of G^T r / sigma^2 [..., D]); g [..., N, 16, D], r [..., N, 16], mask [..., N]."""
    m = mask.astype(jnp.float32)[..., None, None]
    prec = jnp.einsum("...nod,...noe->...de", g * m, g) / noise_var
    lin = jnp.einsum("...nod,...no->...d", g * m, r) / noise_var
    return prec, lin


def posterior(prec, lin, prior_precision: float):
    """The latent's posterior N(mean, P^-1) given the evidence: (mean [..., D], P [..., D, D])
    with P = lambda I + prec, mean = P^-1 lin."""
    d = lin.shape[-1]
    p = prec + prior_precision * jnp.eye(d, dtype=jnp.float32)
    return jnp.linalg.solve(p, lin[..., None])[..., 0], p


def sequential_loss(cfg, net: WindowNet, params, w: Windows, valid):
    """The predictor's training loss on episodes: w Windows [B, A, W], valid bool [B, A]
    (the actions stored). Each action's windows are predicted with the latent's posterior
    mean given the episode's earlier actions (z = 0 for the first); float32 [], the mean
    squared error per output over the valid windows."""
    tau = cfg.window_frames / 60.0
    r, g = residuals(net, params, w, tau)                                   # [B, A, W, 16(, D)]
    mask = jnp.broadcast_to(valid[..., None], r.shape[:-1])
    prec, lin = window_stats(g, r, mask, cfg.noise_var)                      # per action
    before = lambda a: jnp.cumsum(a, axis=1) - a  # noqa: E731  (the actions before each)
    z, _ = posterior(before(prec), before(lin), cfg.prior_precision)         # [B, A, D]
    err = r - jnp.einsum("bawod,bad->bawo", g, z)
    m = mask.astype(jnp.float32)
    return jnp.sum(jnp.mean(err ** 2, -1) * m) / jnp.maximum(jnp.sum(m), 1.0)


class PredictorState(train_state.TrainState):
    """flax TrainState of the predictor (params, Adam)."""


@functools.lru_cache(maxsize=None)
def make_net(hidden: int, mass_latent: int, force_latent: int, tau: float,
             gate: bool) -> WindowNet:
    return WindowNet(hidden=hidden, mass_latent=mass_latent, force_latent=force_latent,
                     tau=tau, gate=gate)


@functools.lru_cache(maxsize=None)
def _adam(lr: float):
    return optax.adam(lr)


def net_of(cfg) -> WindowNet:
    return make_net(cfg.hidden, cfg.mass_latent, cfg.force_latent, cfg.window_frames / 60.0,
                    cfg.gate)


def create_predictor(cfg, key) -> PredictorState:
    """Fresh predictor parameters (from ``key``) and Adam(cfg.predictor_lr)."""
    net = net_of(cfg)
    z = jnp.zeros
    dummy = Windows(start=z((N_PUCKS, 4)), end=z((N_PUCKS, 4)), cursor=z((3, 2)),
                    held=jnp.zeros((), jnp.int32))
    params = jax.jit(net.init)(key, dummy)
    ts = PredictorState.create(apply_fn=net.apply, params=params, tx=_adam(cfg.predictor_lr))
    return ts.replace(step=jnp.zeros((), jnp.int32))


def predictor_update(cfg, ts: PredictorState, w: Windows, valid):
    """One Adam step of :func:`sequential_loss`; returns (state, the loss before it)."""
    net = net_of(cfg)
    loss, grads = jax.value_and_grad(
        lambda p: sequential_loss(cfg, net, p, w, valid))(ts.params)
    return ts.apply_gradients(grads=grads), loss
