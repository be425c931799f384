"""Novelty: does a VAE cover partner behaviour that its training population does not?

GAMMA's claim is that partners sampled from the VAE's latent space reach behaviour the population it was trained
on does not, so a Cooperator trained with them meets fewer surprises. Measured against partners the VAE never saw:

* H, the reference: held-out members of the population (each playing with the training members, seat
  alternating) and, where the layout has them, the 2019 human test trials (both seats);
* G_vae: VAE partners, z ~ N(0, I) once per episode, playing with the training members (seat alternating);
* G_pop: training members playing with the training members (the population as it is);
* R_train: another sample of G_pop's kind, the real training behaviour that precision is measured against.
G_vae, G_pop and the held-out H have the same number of episodes. Every set is cut into full, non-overlapping
chunks of `CHUNK` steps of its modelled player.

Descriptors of a chunk: the modelled player's count of every event type (per 100 steps), standardised by the
mean and std of the union of all sets; and, as a second descriptor, the VAE encoder's posterior mean.
Measures (Kynkäänniemi et al. 2019, k = `K_NEIGHBOURS`): the recall of H by G is the share of H's chunks that
lie within the k-NN radius (within G) of some chunk of G; the precision of G is the share of G's chunks within
the k-NN radius (within the real set R_train + H) of some real chunk, so that noise cannot score as coverage;
and the mean distance from each chunk of H to its nearest chunk of G.
Likelihood of H's actions, per step, on the same chunks: under the VAE, log p(a_chunk) estimated by importance
sampling with q(z | chunk) as the proposal (`IW_SAMPLES` samples); under the population, the mixture
log (1/M) sum_m prod_t pi_m(a_t | s_t) over its M training members.
Two stricter likelihood baselines stand beside that full mixture, because FCP keeps an "init" checkpoint per seed,
an untrained, nearly uniform policy that pulls the mixture toward -ln 6 per step whatever H does: the mixture
without the init members (`None` where the population has no init members, so the full mixture is that baseline,
or only init members, so it has none), and the best single training member, the one whose policy gives H the
highest likelihood (its id is reported).
The claim holds on a layout where G_vae's recall and likelihood of H exceed G_pop's, at a precision of at least
0.8 x G_pop's and a return with the members within 10% of the members' own. Whether G_vae's likelihood also
exceeds each stricter baseline is reported beside the verdict, outside `holds`.
These choices (k, K, chunk, descriptors, set sizes) were fixed before any comparison was looked at.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.distance import cdist

from gamma_coop.data.sequences import Replayer, Sequences, to_sequences
from gamma_coop.data.store import Trajectory, replay_states
from gamma_coop.generative.partner import vae_agent
from gamma_coop.generative.vae import VAE, sampled_log_likelihoods
from gamma_coop.nets.policy import NetConfig, PolicyNet
from gamma_coop.nets.vae import VAEConfig, encode
from gamma_coop.overcooked import EVENTS, Overcooked
from gamma_coop.partners import Agent
from gamma_coop.partners.population import Member
from gamma_coop.populations.dataset import pair_schedule, played_trajectories

K_NEIGHBOURS = 5
IW_SAMPLES = 32
CHUNK = 100
EPISODES = 200          # per set (G_vae, G_pop, R_train, held-out H)
PRECISION_RATIO = 0.8   # G_vae's precision must be at least this x G_pop's
COMPETENCE_RATIO = 0.9  # ... and its return with the members at least this x the members' own


# ------------------------------------------------------------------------------------------ the measures
def knn_radii(points: np.ndarray, k: int) -> np.ndarray:
    """Distance of every point to its k-th nearest neighbour among the others."""
    if len(points) <= k:
        raise ValueError(f"{len(points)} points: need more than k = {k}")
    d = cdist(points, points)
    return np.partition(d, k, axis=1)[:, k]  # column 0 of the sorted row is the point itself


def covered(queries: np.ndarray, support: np.ndarray, k: int) -> np.ndarray:
    """Per query point: does it lie within the k-NN radius of some point of `support`?"""
    return (cdist(queries, support) <= knn_radii(support, k)[None]).any(1)


def recall(reference: np.ndarray, generated: np.ndarray, k: int = K_NEIGHBOURS) -> float:
    """The share of the reference's points inside the generated set's k-NN manifold."""
    return float(covered(reference, generated, k).mean())


def precision(generated: np.ndarray, real: np.ndarray, k: int = K_NEIGHBOURS) -> float:
    """The share of the generated points inside the real set's k-NN manifold."""
    return float(covered(generated, real, k).mean())


def mean_nn_distance(reference: np.ndarray, generated: np.ndarray) -> float:
    return float(cdist(reference, generated).min(1).mean())


def standardise(sets: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every set scaled by the mean and std of their union (constant columns are left at zero)."""
    union = np.concatenate(list(sets.values()))
    mean, std = union.mean(0), union.std(0)
    std = np.where(std > 0, std, 1.0)
    return {name: (x - mean) / std for name, x in sets.items()}


def iw_log_marginal(log_lik, log_prior, log_proposal):
    """log (1/K) sum_k p(a | z_k) p(z_k) / q(z_k), z_k ~ q: arrays [K, B] -> [B]."""
    return jax.nn.logsumexp(log_lik + log_prior - log_proposal, 0) - jnp.log(log_lik.shape[0])


def gaussian_log_density(z, mean, log_std):
    """log N(z; mean, diag(exp(log_std)^2)), summed over the last axis."""
    return jnp.sum(-0.5 * ((z - mean) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)


# ------------------------------------------------------------------------------------------ chunks
@dataclasses.dataclass
class ChunkSet:
    """Full chunks of the modelled players of some trajectories: windows [N, 4] (row, player, offset, 0) into
    `seqs`, and the episode returns of its trajectories."""
    name: str
    seqs: Sequences
    windows: np.ndarray
    returns: np.ndarray

    @classmethod
    def of(cls, name: str, trajectories: list[Trajectory], seats, chunk: int = CHUNK) -> "ChunkSet":
        """seats(trajectory index, trajectory) -> the modelled players of that trajectory."""
        seqs = to_sequences(trajectories)
        rows = [(r, p, o) for r, t in enumerate(trajectories) for p in seats(r, t)
                for o in range(0, len(t) - chunk + 1, chunk)]
        if not rows:
            raise ValueError(f"{name}: no trajectory has a full chunk of {chunk} steps")
        windows = np.array([(r, p, o, 0) for r, p, o in rows], np.int64)
        return cls(name, seqs, windows, np.array([t.rewards.sum() for t in trajectories], np.float64))


def event_rates(chunks: ChunkSet, chunk: int = CHUNK) -> np.ndarray:
    """[N, len(EVENTS)]: the modelled player's events in each chunk, per 100 steps."""
    seqs = chunks.seqs
    per_step = np.asarray(_events_per_step(seqs.env, seqs.starts, jnp.asarray(seqs.actions, jnp.int32)))
    r, p, o = chunks.windows[:, 0], chunks.windows[:, 1], chunks.windows[:, 2]
    steps = o[:, None] + np.arange(chunk)
    return per_step[r[:, None], steps, p[:, None]].sum(1) * (100.0 / chunk)


@functools.partial(jax.jit, static_argnums=0)
def _events_per_step(env: Overcooked, starts, actions):
    """[N, T, 2, len(EVENTS)] for trajectories replayed from starts [N] with joint actions [N, T, 2]."""
    info = jax.vmap(lambda start, joint: replay_states(env, start, joint)[2])(starts, actions)
    return jnp.stack([info["events"][e] for e in EVENTS], -1)


def posterior_means(vae: VAE, chunks: ChunkSet, batch: int = 256) -> np.ndarray:
    from gamma_coop.generative.adapt import encode_windows
    return encode_windows(vae, Replayer(chunks.seqs, vae.net.obs, CHUNK), chunks.windows, batch)


# ------------------------------------------------------------------------------------------ likelihoods
def vae_log_likelihood(vae: VAE, chunks: ChunkSet, key, samples: int = IW_SAMPLES, batch: int = 64) -> float:
    """Per-step log-likelihood of the chunks' actions under the VAE's prior, importance-weighted with q."""
    replay = Replayer(chunks.seqs, vae.net.obs, CHUNK)
    total, steps = 0.0, 0
    for i in range(0, len(chunks.windows), batch):
        obs, actions, mask = replay(chunks.windows[i:i + batch])
        total += float(_vae_iw(vae.net, vae.params, obs, actions, mask, jax.random.fold_in(key, i), samples).sum())
        steps += int(mask.sum())
    return total / steps


@functools.partial(jax.jit, static_argnums=(0, 6))
def _vae_iw(net: VAEConfig, params, obs, actions, mask, key, samples: int):
    mean, log_std = encode(net, params["encoder"], obs, actions, mask)
    z = mean + jnp.exp(log_std) * jax.random.normal(key, (samples, *mean.shape))
    log_lik = sampled_log_likelihoods(net, params["decoder"], obs, actions, mask, z)
    return iw_log_marginal(log_lik, gaussian_log_density(z, 0.0, jnp.zeros_like(z)),
                           gaussian_log_density(z, mean, log_std))


def population_log_likelihoods(net: NetConfig, member_params, chunks: ChunkSet, mixtures: dict[str, np.ndarray],
                               batch: int = 64) -> tuple[dict[str, float], np.ndarray]:
    """Per-step log-likelihoods of the chunks' actions under the stacked members [M, ...]: under each of `mixtures`
    (name: a boolean mask over the members), a mixture with one member per chunk,
    log (1/|mask|) sum_{m in mask} prod_t pi_m(a_t | s_t); and under each member alone, [M]. One pass over the
    chunks serves them all."""
    replay = Replayer(chunks.seqs, net.obs, CHUNK)
    mixture_totals = dict.fromkeys(mixtures, 0.0)
    member_totals = np.zeros(len(jax.tree.leaves(member_params)[0]))
    steps = 0
    for i in range(0, len(chunks.windows), batch):
        obs, actions, mask = replay(chunks.windows[i:i + batch])
        per_member = _member_log_likelihoods(net, member_params, obs, actions, mask)  # [M, B]
        for name, keep in mixtures.items():
            kept = per_member[np.flatnonzero(keep)]
            mixture_totals[name] += float((jax.nn.logsumexp(kept, 0) - jnp.log(kept.shape[0])).sum())
        member_totals += np.asarray(per_member, np.float64).sum(1)
        steps += int(mask.sum())
    return {name: total / steps for name, total in mixture_totals.items()}, member_totals / steps


def population_baselines(net: NetConfig, member_params, members: list[Member], chunks: ChunkSet) -> tuple[dict, str]:
    """The chunks' per-step log-likelihood under the population's baselines, keyed as in a result row's
    log_likelihood: G_pop (the full mixture), pop_without_init (the mixture of the members whose checkpoint is not
    "init"; None where no member is an init one, or every member is) and best_member; and the best member's id."""
    is_init = np.array([m.checkpoint == "init" for m in members])
    mixtures = {"G_pop": np.ones(len(members), bool)}
    if 0 < is_init.sum() < len(members):
        mixtures["pop_without_init"] = ~is_init
    mixture, single = population_log_likelihoods(net, member_params, chunks, mixtures)
    best = int(np.argmax(single))
    return ({"G_pop": mixture["G_pop"], "pop_without_init": mixture.get("pop_without_init"),
             "best_member": float(single[best])}, members[best].id)


@functools.partial(jax.jit, static_argnums=0)
def _member_log_likelihoods(net: NetConfig, member_params, obs, actions, mask):
    """sum_t log pi_m(a_t | s_t) per member and chunk [M, B]; recurrent members start each chunk from zero."""
    module = PolicyNet(net)
    B = actions.shape[0]

    def one(params):
        def step(hidden, inputs):
            o, a, m = inputs
            hidden, logits, _ = module.apply(params, hidden, o, jnp.zeros(B, bool))
            return hidden, jnp.where(m, jnp.take_along_axis(jax.nn.log_softmax(logits), a[:, None], -1)[:, 0], 0.0)
        xs = (jnp.swapaxes(obs, 0, 1), jnp.swapaxes(actions, 0, 1), jnp.swapaxes(mask, 0, 1))
        return jax.lax.scan(step, module.initial_hidden(B), xs)[1].sum(0)

    return jax.vmap(one)(member_params)


# ------------------------------------------------------------------------------------------ the sets
def _with_members(env: Overcooked, members: Agent, other: Agent, other_ids: np.ndarray, episodes: int,
                  seed: tuple[int, int], name: str) -> ChunkSet:
    """`episodes` episodes of `other` (identities other_ids, cycled) with random training members; `other`
    sits in seat 1 in even episodes, seat 0 in odd ones; its seat is the modelled one."""
    key = jax.random.fold_in(jax.random.PRNGKey(seed[0]), seed[1])
    member_ids = np.random.default_rng(seed).integers(0, members.partner.num_identities, episodes)
    theirs = np.resize(other_ids, episodes)
    trajectories = []
    for seat in (1, 0):
        sel = np.flatnonzero(np.arange(episodes) % 2 == (1 - seat))
        ids = np.stack([member_ids[sel], theirs[sel]], 1) if seat == 1 else np.stack([theirs[sel], member_ids[sel]], 1)
        pair = (members, other) if seat == 1 else (other, members)
        trajectories += played_trajectories(env, *pair, ids, jax.random.fold_in(key, seat),
                                            lambda row, seat=seat: {"modelled": seat})
    return ChunkSet.of(name, trajectories, lambda r, t: (t.meta["modelled"],))


def coverage_sets(vae: VAE, population, humans: list[Trajectory] | None = None, episodes: int = EPISODES,
                  seed: int = 0) -> dict[str, ChunkSet]:
    """H (held-out members; humans), G_vae, G_pop and R_train, as described at the top."""
    if (population.layout, population.dynamics) != (vae.layout, vae.dynamics):
        raise ValueError(f"the population is {population.layout}/{population.dynamics}, the VAE "
                         f"{vae.layout}/{vae.dynamics}")
    heldout = population.indices("heldout")
    if len(heldout) == 0:
        raise ValueError(f"{population.path}: no held-out members to measure coverage against")
    env = Overcooked(population.layout, population.dynamics, horizon=population.horizon)
    members = population.agent("train")
    n_train = members.partner.num_identities
    sets = {
        "H_heldout": _with_members(env, members, population.agent("heldout"), np.arange(len(heldout)),
                                   episodes, (seed, 0), "H_heldout"),
        "G_vae": _with_members(env, members, vae_agent(vae, ("prior",)), np.zeros(1, int), episodes,
                               (seed, 1), "G_vae"),
    }
    for i, name in enumerate(("G_pop", "R_train")):
        ids = pair_schedule(n_train, episodes, np.random.default_rng([seed, 10 + i]))
        sets[name] = _with_members(env, members, members, ids[:, 1], episodes, (seed, 2 + i), name)
    if humans:
        sets["H_human"] = ChunkSet.of("H_human", humans, lambda r, t: t.meta.get("human_seats", (0, 1)))
    return sets


def measure_coverage(vae: VAE, population, humans: list[Trajectory] | None = None, episodes: int = EPISODES,
                     seed: int = 0) -> dict:
    """Every measure of the module docstring, per reference set, for G_vae and G_pop, and the verdict. A reference
    row's log_likelihood holds G_vae, G_pop (the full mixture), pop_without_init and best_member (see
    `population_baselines`); its best_member names that member."""
    sets = coverage_sets(vae, population, humans, episodes, seed)
    references = [name for name in sets if name.startswith("H_")]
    descriptors = {"events": standardise({n: event_rates(s) for n, s in sets.items()}),
                   "latent": {n: posterior_means(vae, s) for n, s in sets.items()}}
    members = population.select("train")
    train = [population.members[i] for i in population.indices("train")]
    key = jax.random.PRNGKey(seed + 1)
    out = {"k": K_NEIGHBOURS, "iw_samples": IW_SAMPLES, "chunk": CHUNK, "episodes": episodes,
           "chunks": {n: len(s.windows) for n, s in sets.items()},
           "return": {n: float(sets[n].returns.mean()) for n in ("G_vae", "G_pop")},
           "train_members": len(train), "init_members": sum(m.checkpoint == "init" for m in train),
           "references": {}}
    for ref in references:
        baselines, best = population_baselines(population.net, members, train, sets[ref])
        row = {"log_likelihood": {"G_vae": vae_log_likelihood(vae, sets[ref], key), **baselines}, "best_member": best}
        for desc, x in descriptors.items():
            real = np.concatenate([x["R_train"], x[ref]])
            row[desc] = {g: {"recall": recall(x[ref], x[g]), "precision": precision(x[g], real),
                             "nn_distance": mean_nn_distance(x[ref], x[g])} for g in ("G_vae", "G_pop")}
        out["references"][ref] = row
    out["verdict"] = {ref: verdict(row, out["return"]) for ref, row in out["references"].items()}
    return out


# the stricter likelihood baselines: (key in a row's log_likelihood, the verdict's key for G_vae's being higher, label)
STRICTER = (("pop_without_init", "likelihood_vs_pop_without_init", "mixture without init"),
            ("best_member", "likelihood_vs_best_member", "best member"))


def verdict(row: dict, returns: dict) -> dict:
    """Which parts of the claim hold for one reference set (on the event descriptor); and, outside `holds`, whether
    the VAE's likelihood of H beats each stricter baseline too (None where there is no mixture without init)."""
    ev, ll = row["events"], row["log_likelihood"]
    parts = {"recall": ev["G_vae"]["recall"] > ev["G_pop"]["recall"],
             "likelihood": ll["G_vae"] > ll["G_pop"],
             "precision": ev["G_vae"]["precision"] >= PRECISION_RATIO * ev["G_pop"]["precision"],
             "competence": returns["G_vae"] >= COMPETENCE_RATIO * returns["G_pop"]}
    stricter = {vs: None if ll[base] is None else ll["G_vae"] > ll[base] for base, vs, _ in STRICTER}
    return {**parts, "holds": all(parts.values()), **stricter}


TABLE_HEADERS = ("H (chunks)", "set", "recall", "precision", "NN distance", "recall (latent)", "precision (latent)",
                 "log-lik of H / step", "return with members", "claim holds")


def table_rows(result: dict) -> list[tuple[list[str], bool]]:
    """`measure_coverage`'s result as table rows (cells under TABLE_HEADERS), each with whether its last cell is a
    success to show: the claim's verdict (and what fails) stands in G_vae's row; below G_pop's, each stricter
    likelihood baseline has a row with its likelihood of H and whether G_vae's is higher."""
    rows = []
    for ref, row in result["references"].items():
        holds = result["verdict"][ref]
        failed = ", ".join(k for k, ok in holds.items()
                           if k not in ("holds", *(vs for _, vs, _ in STRICTER)) and not ok)
        label = f"{ref} ({result['chunks'][ref]})"
        ll = row["log_likelihood"]
        for g in ("G_vae", "G_pop"):
            ev, lat = row["events"][g], row["latent"][g]
            verdict = ("yes" if holds["holds"] else f"no: {failed}") if g == "G_vae" else ""
            rows.append(([label, g, f"{ev['recall']:.3f}", f"{ev['precision']:.3f}", f"{ev['nn_distance']:.2f}",
                          f"{lat['recall']:.3f}", f"{lat['precision']:.3f}", f"{ll[g]:.3f}",
                          f"{result['return'][g]:.1f}", verdict], g == "G_vae" and holds["holds"]))
        if "best_member" not in ll:  # a result measured before the stricter baselines existed
            continue
        for base, vs, name in STRICTER:
            if holds[vs] is None:
                likelihood = "same as full (no init members)" if result["init_members"] == 0 else "none (only init)"
            else:
                likelihood = f"{ll[base]:.3f}"
            name += f" {row['best_member']}" if base == "best_member" else ""
            higher = "" if holds[vs] is None else f"VAE higher: {'yes' if holds[vs] else 'no'}"
            rows.append(([label, name, "", "", "", "", "", likelihood, "", higher], bool(holds[vs])))
    return rows


def claim_text(holds: dict) -> str:
    """One reference set's verdict in a few words: the claim, then whether G_vae's likelihood of H is above each
    stricter baseline's (left out where there is none, or the result predates them)."""
    above = [f"{name}: {'yes' if holds[vs] else 'no'}" for _, vs, name in STRICTER if holds.get(vs) is not None]
    claim = "holds" if holds["holds"] else "no"
    return f"{claim} (log-lik above {', '.join(above)})" if above else claim
