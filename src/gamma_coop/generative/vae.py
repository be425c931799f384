"""Training the GAMMA VAE on joint trajectories, and choosing the model by a KL target.

The objective is the ELBO of the paper's Eq. 1 on chunks of `chunk` steps cut at random offsets (drawn anew
every epoch) from one player of a trajectory:

    ELBO(chunk) = E_{z ~ q(z | chunk)} [ sum_t log p(a_t | z, tau_0..t-1) ] - beta * KL(q(z | chunk) || N(0, I))

(one-sample reparameterised estimate; the loss is -ELBO summed over a batch and divided by its number of steps).
After every epoch the validation log-likelihood and KL are measured, and for each target in `kl_targets` one
epoch's model is kept. `kl_target` (32 by default, 7 for forced_coordination with CoMeDi, as in the paper) names
the model the artifact serves. The config's `schedule` says how beta moves and which epoch is kept:

* "band" (ours, the default): beta follows `beta_schedule` (below); the kept model has the best validation
  log-likelihood among the epochs whose validation KL lies in [SERVED_KL_FLOOR x target, target) (among those under the
  target when none does);
* "official" (the official code's): beta linear from `beta_start` to `beta_end` (0.01 -> 1) over the epochs, and
  the kept model has the best validation log-likelihood among the epochs whose KL is under the target, with no
  lower bound. It implies beta_schedule "linear" (the config records it so; the "kl" fields go unused).

The band's selection means something only if validation KL comes down to the target while the model is good,
so its beta_schedule is one of:

* "kl" (training a VAE): `warmup_epochs` at `beta_start` (0.01: the latent is nearly free, so the encoder learns
  to use it and KL rises well above the target), then after every epoch beta moves one step, times or divided by
  `beta_step`, towards holding validation KL inside `beta_control_band` x the target: up while KL is above the
  band, down while below, kept while inside, always within [beta_min, beta_end] (beta_min 1e-4: on some
  layouts, e.g. multi_strategy_counter, KL stays under the band at 0.01). The paper's schedule is linear in epochs
  "to control a target value for the KL"; geometric steps reach the needed beta, which can be anywhere in
  1e-4 .. 1, in a few epochs. KL answers beta with a lag of an epoch or two, so it can overshoot the band; the
  selection's band (above) is what makes the served model one whose KL is near its target;
* "linear": beta_start -> beta_end linearly over the epochs (fine-tuning: DFT at a constant beta, FFT 0.01 -> 2).

Fine-tuning (GAMMA-HA) reuses the same loop: `train="decoder"` freezes the encoder (DFT); `train="all"` is FFT.
It sets beta_schedule "linear" itself and keeps the base model's `schedule`, hence its selection rule.
At the end the served model's aggregate posterior is measured: the mean and full covariance of its encoder means
over a fixed random set of training chunks, the sampler "aggregate" = N(mean, cov) beside the prior N(0, I).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax
from rich.console import Console

from gamma_coop.artifacts import (MANIFEST, CheckpointError, code_version, load_checkpoint, read_checkpoint,
                                  read_manifest, save_checkpoint, write_manifest)
from gamma_coop.data.sequences import Replayer, Sequences, covering_windows, random_windows
from gamma_coop.nets.vae import VAEConfig, decode, encode, init_vae
from gamma_coop.overcooked import example_obs
from gamma_coop.progress import track
from gamma_coop.training import ResumableRun

VAE_FORMAT = "gamma-vae-v2"  # v2: the GRU written out (sequences hoist its input half), new parameter names
SERVED_KL_FLOOR = 0.7  # "band": a served model's validation KL lies in [SERVED_KL_FLOOR x target, target)
KL_TARGETS = (1, 2, 3, 5, 7, 10, 15, 22, 32, 46, 68, 100, 150)
SCHEDULES = ("band", "official")
MODELS = "models.npz"
AGGREGATE = "aggregate"    # the sampler N(mean, cov) of the encoder means over training chunks
AGGREGATE_WINDOWS = 4096   # the training chunks it is measured on, at most
MIN_VARIANCE = 1e-6        # added to its covariance, whose Cholesky factor needs it positive definite (a latent
                           # dimension the encoder ignores has no spread; human_diag's std floor 1e-3, squared)


@dataclasses.dataclass(frozen=True)
class VAETrainConfig:
    net: VAEConfig = VAEConfig()
    epochs: int = 40
    batch: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    max_grad_norm: float = 1.0
    beta_start: float = 0.01
    beta_end: float = 1.0
    beta_min: float = 1e-4        # "kl": the lowest beta the control may reach (below beta_start)
    schedule: str = "band"        # "band" (ours) or "official" (linear beta, selection with no lower bound)
    beta_schedule: str = "kl"     # "kl" (controlled towards the KL target) or "linear"; "official" makes it linear
    warmup_epochs: int = 3        # "kl": epochs at beta_start before the control starts
    beta_step: float = 1.5        # "kl": the factor of one step
    beta_control_band: tuple[float, float] = (0.75, 0.95)  # "kl": where validation KL is held, x kl_target
    chunk: int = 100
    val_fraction: float = 0.3     # of the trajectories (both players of a trajectory stay on one side)
    val_windows: int = 2048       # a fixed random subset of the validation windows, measured every epoch
    kl_targets: tuple[float, ...] = KL_TARGETS
    kl_target: float = 32
    train: str = "all"            # "all" or "decoder" (decoder-only fine-tuning)
    seed: int = 0

    def __post_init__(self):
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {', '.join(SCHEDULES)}, not {self.schedule!r}")
        if self.schedule == "official":  # the official code anneals beta linearly; recorded so in the manifest
            object.__setattr__(self, "beta_schedule", "linear")
        if self.train not in ("all", "decoder"):
            raise ValueError(f"train must be 'all' or 'decoder', not {self.train!r}")
        if self.kl_target not in self.kl_targets:
            raise ValueError(f"kl_target {self.kl_target} is not one of kl_targets {list(self.kl_targets)}")
        if self.epochs < 1 or self.batch < 1 or self.chunk < 1:
            raise ValueError("epochs, batch and chunk must be positive")
        if self.beta_schedule not in ("kl", "linear"):
            raise ValueError(f"beta_schedule must be 'kl' or 'linear', not {self.beta_schedule!r}")
        if self.beta_schedule == "kl" and not 0 < self.beta_min <= self.beta_start:
            raise ValueError(f"beta_min must be in (0, beta_start], not {self.beta_min}")
        if not (0 < self.beta_control_band[0] < self.beta_control_band[1] <= 1) or self.beta_step <= 1:
            raise ValueError(f"beta_control_band must be 0 < low < high <= 1 and beta_step > 1 (got "
                             f"{self.beta_control_band}, {self.beta_step})")

    def beta(self, epoch: int, val_kl: tuple[float, ...] = (), betas: tuple[float, ...] = ()) -> float:
        """beta for `epoch`, given the validation KL and beta of the epochs before it (the "kl" schedule's
        feedback; both come from the run's history, so a resumed run continues the same sequence)."""
        if self.beta_schedule == "linear":
            if self.epochs == 1:
                return self.beta_end
            return self.beta_start + (self.beta_end - self.beta_start) * epoch / (self.epochs - 1)
        if epoch < self.warmup_epochs or not betas:
            return self.beta_start
        low, high = (f * self.kl_target for f in self.beta_control_band)
        kl, beta = val_kl[-1], betas[-1]
        beta = beta * self.beta_step if kl > high else beta / self.beta_step if kl < low else beta
        return float(min(max(beta, self.beta_min), self.beta_end))

    @property
    def served_kl_floor(self) -> Optional[float]:
        """The lowest validation KL a kept model may have, as a fraction of its target (None: no lower bound)."""
        return SERVED_KL_FLOOR if self.schedule == "band" else None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "VAETrainConfig":
        d = dict(d)
        d["net"] = VAEConfig.from_dict(d["net"])
        d["kl_targets"] = tuple(d["kl_targets"])
        d["beta_control_band"] = tuple(d.pop("kl_band", None) or d.get("beta_control_band", cls.beta_control_band))
        return cls(**d)


def elbo_terms(cfg: VAEConfig, params, obs, actions, mask, key):
    """Per chunk: (reconstruction log-likelihood sum_t log p(a_t | z) with z ~ q [B], KL(q || N(0, I)) [B])."""
    mean, log_std = encode(cfg, params["encoder"], obs, actions, mask)
    z = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    logp = log_likelihoods(cfg, params["decoder"], obs, actions, mask, z)
    return logp.sum(1), gaussian_kl(mean, log_std)


def gaussian_kl(mean, log_std):
    """KL(N(mean, diag(exp(log_std)^2)) || N(0, I)), summed over the latent."""
    return 0.5 * jnp.sum(mean ** 2 + jnp.exp(2 * log_std) - 1 - 2 * log_std, -1)


def log_likelihoods(cfg: VAEConfig, dec_params, obs, actions, mask, z):
    """log p(a_t | z, history) per step [B, T], 0 where masked."""
    logits = jax.nn.log_softmax(decode(cfg, dec_params, obs, z, mask))
    return jnp.where(mask, jnp.take_along_axis(logits, actions[..., None].astype(jnp.int32), -1)[..., 0], 0.0)


def sampled_log_likelihoods(cfg: VAEConfig, dec_params, obs, actions, mask, z):
    """sum_t log p(a_t | z_k, history) per sample and chunk [K, B], for K latent samples z [K, B, L] of each of the
    chunks [B, T] (the chunks repeated K times, one decoder pass)."""
    K, B = z.shape[:2]
    rep = lambda x: jnp.broadcast_to(x, (K, *x.shape)).reshape(K * B, *x.shape[1:])  # noqa: E731
    ll = log_likelihoods(cfg, dec_params, rep(obs), rep(actions), rep(mask), z.reshape(K * B, -1))
    return ll.sum(1).reshape(K, B)


def loss_fn(cfg: VAEConfig, params, obs, actions, mask, key, beta):
    recon, kl = elbo_terms(cfg, params, obs, actions, mask, key)
    steps = jnp.maximum(mask.sum(), 1)
    return (-recon.sum() + beta * kl.sum()) / steps, (recon.sum() / steps, kl.mean())


def select_epochs(val_ll, val_kl, targets, band: Optional[float] = SERVED_KL_FLOOR) -> list[Optional[int]]:
    """For each KL target t, the epoch with the best validation log-likelihood among those whose validation KL
    lies in [band x t, t); when none does, among those under t (None when no epoch is under t). A lower KL can
    score a better likelihood (a latent the decoder barely uses generalises as well), so the band is what keeps
    the served model at the information its target asks for. band None: among all epochs under t (the official
    rule)."""
    val_ll, val_kl = np.asarray(val_ll, float), np.asarray(val_kl, float)
    out = []
    for target in targets:
        under = np.flatnonzero(val_kl < target)
        near = under if band is None else under[val_kl[under] >= band * target]
        ok = near if len(near) else under
        out.append(int(ok[np.argmax(val_ll[ok])]) if len(ok) else None)
    return out


def optimizer(cfg: VAETrainConfig):
    opt = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adamw(cfg.lr, weight_decay=cfg.weight_decay))
    if cfg.train == "all":
        return opt
    return optax.multi_transform({"train": opt, "frozen": optax.set_to_zero()},
                                 {"encoder": "frozen", "decoder": "train"})


def make_train_step(net: VAEConfig, opt: optax.GradientTransformation):
    """One jitted ELBO step: ((params, opt_state), (obs, actions, mask), key, beta) -> (new state, (loss, ll, kl))
    (`gamma bench vae` times this function)."""
    @jax.jit
    def train_step(state_pv, batch, key, beta):
        params, opt_state = state_pv
        obs, actions, mask = batch
        (loss, (ll, kl)), grads = jax.value_and_grad(
            lambda p: loss_fn(net, p, obs, actions, mask, key, beta), has_aux=True)(params)
        updates, opt_state = opt.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), (loss, ll, kl)
    return train_step


def split_rows(n: int, val_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    if n < 2:
        raise ValueError("the VAE needs at least two trajectories (one for validation)")
    order = rng.permutation(n)
    n_val = min(n - 1, max(1, int(round(val_fraction * n))))
    return np.sort(order[n_val:]), np.sort(order[:n_val])


@dataclasses.dataclass
class VAE:
    """A trained VAE: config, the served model's params, and the manifest (selection table, samplers)."""
    path: Optional[Path]
    layout: str
    dynamics: str
    horizon: int
    net: VAEConfig
    params: dict
    manifest: dict

    def sampler(self, name: str = "prior") -> tuple[np.ndarray, np.ndarray]:
        """(mean [L], scale [L, L]) of a latent sampler, z = mean + scale @ eps with eps ~ N(0, I): "prior" =
        N(0, I); "aggregate" = N(mean, cov) of the served model's encoder means over training chunks; fine-tuned
        models add "human" = N(z_bar, I) and "human_diag" = N(z_bar, diag(empirical variance)). A diagonal
        sampler's scale is diag(std)."""
        samplers = self.manifest.get("samplers", {})
        if name == "prior":
            return np.zeros(self.net.latent, np.float32), np.eye(self.net.latent, dtype=np.float32)
        if name == AGGREGATE:
            if AGGREGATE not in self.manifest:
                raise ValueError(f"{self.path}: this VAE predates the {AGGREGATE!r} sampler (its manifest has no "
                                 f"aggregate-posterior statistics); train it again to sample z from it")
            stats = self.manifest[AGGREGATE]
            return np.asarray(stats["mean"], np.float32), np.asarray(stats["scale"], np.float32)
        if name not in samplers:
            has = ["prior", *([AGGREGATE] if AGGREGATE in self.manifest else []), *samplers]
            raise ValueError(f"{self.path}: no sampler {name!r} (has: {', '.join(has)})")
        return np.asarray(samplers[name]["mean"], np.float32), np.diag(np.asarray(samplers[name]["std"], np.float32))


def train_vae(seqs: Sequences, cfg: VAETrainConfig, out: Path, *, source: str, resume: bool = False,
              init_params: Optional[dict] = None, extra: Optional[dict] = None,
              console: Optional[Console] = None) -> VAE:
    """Train on `seqs` (a validation split of its trajectories held back), write the artifact directory `out`:
    manifest.json, models.npz (one model per reachable KL target), metrics.csv, checkpoint.npz (resume)."""
    out = Path(out)
    console = console or Console(stderr=True)
    if (out / MANIFEST).exists() and not resume:
        raise CheckpointError(f"{out} already holds a VAE; choose another directory (or --resume to reuse it)")
    if note := seqs.absent_note(source):
        console.print(note)
    rng = np.random.default_rng(cfg.seed)
    train_rows, val_rows = split_rows(len(seqs), cfg.val_fraction, rng)
    val_all = covering_windows(seqs, cfg.chunk, val_rows)
    val_w = val_all[np.sort(rng.choice(len(val_all), min(cfg.val_windows, len(val_all)), replace=False))]
    replay = Replayer(seqs, cfg.net.obs, cfg.chunk, cached=True)
    key = jax.random.PRNGKey(cfg.seed)
    obs0 = example_obs(seqs.env.layout.name, cfg.net.obs)
    params = init_params if init_params is not None else init_vae(cfg.net, jax.random.fold_in(key, 1), obs0)
    opt = optimizer(cfg)
    state = {"params": params, "opt_state": opt.init(params),
             "kept": [params] * len(cfg.kl_targets)}  # per target: the model selected so far
    run = ResumableRun(out, {"config": cfg.to_dict(), "data": seqs.fingerprint(source)}, resume=resume,
                       what="VAE run", counter="epoch", tag="vae")
    state, history, start = run.restore(state)
    served = cfg.kl_targets.index(cfg.kl_target)

    train_step = make_train_step(cfg.net, opt)
    t0 = time.perf_counter()
    with track("vae", cfg.epochs, "epochs", completed=start, console=console) as update:
        for epoch in range(start, cfg.epochs):
            beta = cfg.beta(epoch, tuple(h["val_kl"] for h in history), tuple(h["beta"] for h in history))
            windows = random_windows(np.random.default_rng([cfg.seed, epoch]), seqs, cfg.chunk, train_rows)
            windows = windows[np.random.default_rng([cfg.seed, epoch, 1]).permutation(len(windows))]
            batch = min(cfg.batch, len(windows))
            pv, losses = (state["params"], state["opt_state"]), []
            for b in range(len(windows) // batch):
                pv, metrics = train_step(pv, replay(windows[b * batch:(b + 1) * batch]),
                                         jax.random.fold_in(jax.random.fold_in(key, epoch), b), beta)
                losses.append(metrics)
            state["params"], state["opt_state"] = pv
            train_loss, train_ll, train_kl = np.asarray(jax.device_get(losses)).mean(0)
            val = evaluate(cfg.net, state["params"], replay, val_w, jax.random.fold_in(key, 10**6))
            history.append({"epoch": epoch, "beta": beta, "train_loss": float(train_loss),
                            "train_ll": float(train_ll), "train_kl": float(train_kl),
                            **{f"val_{k}": v for k, v in val.items()}})
            chosen = select_epochs([h["val_ll"] for h in history], [h["val_kl"] for h in history], cfg.kl_targets,
                                   band=cfg.served_kl_floor)
            state["kept"] = [state["params"] if c == epoch else kept for c, kept in zip(chosen, state["kept"])]
            history[-1]["served_epoch"] = chosen[served]  # the epoch the run would serve if it ended here
            run.save(state, history, epoch + 1)
            update(f"beta {beta:.3g}  val ll/step {val['ll']:.3f}  KL {val['kl']:.1f}  acc {val['accuracy']:.3f}")

    chosen = select_epochs([h["val_ll"] for h in history], [h["val_kl"] for h in history], cfg.kl_targets,
                           band=cfg.served_kl_floor)
    selection = [{"kl_target": t, "epoch": c, **({k: history[c][f"val_{k}"] for k in ("ll", "kl", "accuracy")}
                                                 if c is not None else {})}
                 for t, c in zip(cfg.kl_targets, chosen)]
    run.close()
    if chosen[served] is None:
        raise CheckpointError(f"no epoch reached a validation KL under the target {cfg.kl_target} "
                              f"(lowest {min(h['val_kl'] for h in history):.1f}); train longer or pick a larger "
                              f"kl_target; the per-epoch metrics are in {out / 'metrics.csv'}")
    served_kl = history[chosen[served]]["val_kl"]
    band = cfg.served_kl_floor  # without a band, a KL far under the target is the rule's choice, not a warning
    if band is not None and math.isfinite(cfg.kl_target) and served_kl < band * cfg.kl_target:
        console.print(f"[yellow]VAE: the served model's validation KL is {served_kl:.1f}, under {band} x its target "
                      f"{cfg.kl_target:g} (the highest KL of any epoch: {max(h['val_kl'] for h in history):.1f}); "
                      f"the data or the epochs do not let the latent carry that much[/]")
    kept = {target_key(t): state["kept"][i] for i, (t, c) in enumerate(zip(cfg.kl_targets, chosen)) if c is not None}
    save_checkpoint(out / MODELS, kept, {"targets": list(kept)})
    aggregate_on = aggregate_windows(seqs, cfg.chunk, train_rows, cfg.seed)
    means = posterior_means(cfg.net, state["kept"][served]["encoder"], replay, aggregate_on)
    aggregate = {**aggregate_posterior(means), "windows": len(aggregate_on)}
    env = seqs.env
    manifest = {"format": VAE_FORMAT, "layout": env.layout.name, "dynamics": env.dynamics,
                "horizon": env.horizon, "net": dataclasses.asdict(cfg.net), "config": cfg.to_dict(),
                "data": {"source": source, "trajectories": len(seqs), "train_trajectories": len(train_rows),
                         "val_trajectories": len(val_rows), "val_windows": len(val_w), "val_rows": val_rows.tolist()},
                "kl_target": cfg.kl_target, "schedule": cfg.schedule, "selection": selection,
                "served": selection[served], AGGREGATE: aggregate, "wall_s": time.perf_counter() - t0, **(extra or {})}
    manifest["code_version"] = code_version()
    write_manifest(out, manifest)
    return load_vae(out)


def aggregate_windows(seqs: Sequences, chunk: int, rows: np.ndarray, seed: int) -> np.ndarray:
    """The training chunks the aggregate posterior is measured on: random windows of `rows` as an epoch draws
    them (from a stream of their own), a fixed random AGGREGATE_WINDOWS of them when there are more."""
    rng = np.random.default_rng([seed, 10**6])  # the epochs draw from [seed, epoch]
    windows = random_windows(rng, seqs, chunk, rows)
    if len(windows) <= AGGREGATE_WINDOWS:
        return windows
    return windows[np.sort(rng.choice(len(windows), AGGREGATE_WINDOWS, replace=False))]


def aggregate_posterior(means: np.ndarray) -> dict:
    """The moments of encoder means [N, L], as the manifest keeps them: mean, covariance (ddof 1; the identity
    from a single chunk, which has no spread to measure) and `scale`, the lower-triangular Cholesky factor of
    cov + MIN_VARIANCE I."""
    means = np.asarray(means, np.float64)
    cov = np.atleast_2d(np.cov(means, rowvar=False)) if len(means) > 1 else np.eye(means.shape[1])
    scale = np.linalg.cholesky(cov + MIN_VARIANCE * np.eye(len(cov)))
    return {"mean": means.mean(0).tolist(), "cov": cov.tolist(), "scale": scale.tolist()}


def posterior_means(cfg: VAEConfig, enc_params, replay: Replayer, windows: np.ndarray, batch: int = 256) -> np.ndarray:
    """Posterior means [N, L] of the windows, in batches of one shape (the last one padded with repeats), so a new
    number of windows does not compile the encoder again."""
    n = len(windows)
    if n == 0:
        return np.zeros((0, cfg.latent), np.float32)
    padded = np.concatenate([windows, np.repeat(windows[-1:], -n % batch, 0)])
    out = [np.asarray(_posterior_mean(cfg, enc_params, replay(padded[i:i + batch])))
           for i in range(0, len(padded), batch)]
    return np.concatenate(out)[:n]


@functools.partial(jax.jit, static_argnums=0)
def _posterior_mean(cfg: VAEConfig, enc_params, batch):
    obs, actions, mask = batch
    return encode(cfg, enc_params, obs, actions, mask)[0]


def sample_latent(mean, scale, eps):
    """z = mean + scale @ eps for standard normal eps [..., L]. At full float32 precision (a GPU's default may
    round to TF32) a diagonal scale gives exactly mean + std * eps, the draw from before scales were matrices."""
    return mean + jnp.matmul(eps, scale.T, precision=jax.lax.Precision.HIGHEST)


def evaluate(cfg: VAEConfig, params, replay: Replayer, windows: np.ndarray, key, batch: int = 256) -> dict:
    """Validation metrics over windows: `ll` = mean per-step log p(a | z) with z ~ q (the ELBO's reconstruction
    term; fixed key), `kl` = mean KL per chunk, `accuracy` = per-step argmax accuracy with z = the posterior
    mean, `elbo` = (reconstruction - KL) per step."""
    sums = np.zeros(4)
    for i in range(0, len(windows), batch):
        sums += np.asarray(_eval_batch(cfg, params, replay(windows[i:i + batch]), jax.random.fold_in(key, i)))
    ll, kl_sum, correct, steps = sums[0], sums[1], sums[2], sums[3]
    return {"ll": ll / steps, "kl": kl_sum / len(windows), "accuracy": correct / steps,
            "elbo": (ll - kl_sum) / steps}


@functools.partial(jax.jit, static_argnums=0)
def _eval_batch(cfg: VAEConfig, params, batch, key):
    obs, actions, mask = batch
    recon, kl = elbo_terms(cfg, params, obs, actions, mask, key)
    mean, _ = encode(cfg, params["encoder"], obs, actions, mask)
    logits = decode(cfg, params["decoder"], obs, mean, mask)
    correct = jnp.sum((logits.argmax(-1) == actions) & mask)
    return jnp.stack([recon.sum(), kl.sum(), correct, mask.sum()]).astype(jnp.float32)


def target_key(target: float) -> str:
    """How a KL target names its model in models.npz: 32 -> "32", 7.5 -> "7.5", inf -> "inf"."""
    return f"{float(target):g}"


def load_vae(path: Path, kl_target: Optional[float] = None) -> VAE:
    """The VAE in `path`: the model of its configured KL target, or of another target that has one."""
    path = Path(path)

    def parse(m):
        if m.get("format") != VAE_FORMAT:
            raise ValueError(f"format {m.get('format')!r}, not {VAE_FORMAT!r}: made by an older version, "
                             f"train it again")
        net = VAEConfig.from_dict(m["net"])
        return (net, target_key(m["kl_target"] if kl_target is None else kl_target),
                init_vae(net, jax.random.PRNGKey(0), example_obs(m["layout"], net.obs)))

    manifest, (net, target, template) = read_manifest(path, "VAE", parse)
    manifest.setdefault("schedule", "band")  # made before schedules were named: all were band
    targets = read_checkpoint(path / MODELS)[0].get("targets", [])
    if target not in targets:
        raise CheckpointError(f"{path}: no model for KL target {target} (has {', '.join(targets)})")
    models, _ = load_checkpoint(path / MODELS, {t: template for t in targets}, finite=True)
    return VAE(path, manifest["layout"], manifest["dynamics"], int(manifest["horizon"]), net, models[target], manifest)
