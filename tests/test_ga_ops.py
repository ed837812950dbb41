"""GA operators, breeding and config (wcore.ga, SPEC 4, paper 4.3)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wcore.ga import (
    PAPER_GENES,
    GAConfig,
    Gene,
    bounds,
    breed,
    cx_blend,
    cx_uniform,
    evolve,
    generation_rng,
    genes_from_dict,
    genes_to_dict,
    genome_rewards,
    initial_population,
    known_fitness,
    mut_gaussian,
    mut_uniform_reset,
    ranking,
    round_genome,
    sel_tournament,
    sel_truncation,
)
from wcore.validate import JobError

LO, HI = bounds(PAPER_GENES)
A = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
B = (1.9, 1.8, 1.7, 1.6, 1.5, 1.4)


def sphere(genomes):
    """A toy fitness, best at every gene = 1.3."""
    return [-sum((x - 1.3) ** 2 for x in g) for g in genomes]


def within(genome, lo=LO, hi=HI):
    return all(lo_ <= x <= hi_ for x, lo_, hi_ in zip(genome, lo, hi, strict=True))


# ------------------------------------------------------------------ selection


def test_tournament_picks_the_best_of_its_sample():
    fitness = [5.0, 1.0, 9.0, 3.0, 7.0]
    # k = population: the sample is everyone, so the best always wins.
    assert sel_tournament(fitness, 20, np.random.default_rng(0), k=5) == [2] * 20
    # Drawn without replacement, a winner beats k-1 others: the k-1 worst never win.
    picks = sel_tournament(fitness, 2000, np.random.default_rng(1), k=3)
    assert set(picks) == {0, 2, 4}
    # The best wins every tournament it is in: P = 1 - C(4,3)/C(5,3) = 0.6.
    assert picks.count(2) / len(picks) == pytest.approx(0.6, abs=0.04)


def test_tournament_ties_go_to_the_lowest_index():
    assert sel_tournament([1.0, 4.0, 4.0, 4.0], 10, np.random.default_rng(0), k=4) == [1] * 10


def test_tournament_size_one_is_uniform_random():
    picks = sel_tournament([0.0, 1.0, 2.0, 3.0], 4000, np.random.default_rng(2), k=1)
    assert np.bincount(picks, minlength=4) == pytest.approx([1000] * 4, abs=120)


def test_truncation_draws_only_from_the_fittest_fraction():
    fitness = [0.3, 0.9, -2.0, 0.5, 0.1, 0.8]
    picks = sel_truncation(fitness, 600, np.random.default_rng(0), fraction=0.5)
    assert set(picks) == {1, 5, 3}
    assert sel_truncation(fitness, 5, np.random.default_rng(0), fraction=0.01) == [1] * 5  # at least one


def test_ranking_is_best_first_and_stable():
    assert ranking([2.0, 5.0, 2.0, -1.0, 5.0]) == [1, 4, 0, 2, 3]


def test_selection_rejects_nan_fitness():
    with pytest.raises(ValueError, match="NaN"):
        sel_tournament([1.0, float("nan")], 1, np.random.default_rng(0), k=2)


# ------------------------------------------------------------------ crossover


def test_uniform_crossover_children_take_each_gene_from_a_parent():
    rng = np.random.default_rng(3)
    for _ in range(200):
        c1, c2 = cx_uniform(A, B, rng, LO, HI, swap_prob=0.5)
        for i in range(len(A)):
            assert {c1[i], c2[i]} == {A[i], B[i]}  # gene-wise swap, exact values
    assert cx_uniform(A, B, rng, LO, HI, swap_prob=0.0) == (A, B)
    assert cx_uniform(A, B, rng, LO, HI, swap_prob=1.0) == (B, A)


def test_blend_crossover_stays_in_the_stretched_segment_and_bounds():
    rng = np.random.default_rng(4)
    a, b = (0.2, 1.0, 1.9), (0.6, 1.0, 1.1)
    lo, hi = [0.0] * 3, [2.0] * 3
    for _ in range(500):
        for child in cx_blend(a, b, rng, lo, hi, alpha=0.5):
            assert within(child, lo, hi)
            assert 0.0 <= child[0] <= 0.8 + 1e-12  # [0.2, 0.6] stretched by 0.2 each side
            assert child[1] == 1.0  # equal parents: the gene cannot move
    for _ in range(100):  # alpha = 0: strictly between the parents
        c1, c2 = cx_blend(a, b, rng, lo, hi, alpha=0.0)
        assert 0.2 <= c1[0] <= 0.6 and 1.1 <= c2[2] <= 1.9


def test_blend_crossover_hand_worked():
    # gamma = (1 + 2 alpha) u - alpha with u the rng's first draws.
    u = np.random.default_rng(5).random(2)
    gamma = 2 * u - 0.5
    c1, c2 = cx_blend((0.5, 1.0), (1.5, 1.0), np.random.default_rng(5), [0, 0], [2, 2], alpha=0.5)
    assert c1[0] == pytest.approx(0.5 + gamma[0]) and c2[0] == pytest.approx(1.5 - gamma[0])
    assert c1[1] == c2[1] == 1.0


# ------------------------------------------------------------------ mutation


def test_gaussian_mutation_respects_bounds_over_many_draws():
    rng = np.random.default_rng(6)
    edge = (0.0, 2.0, 0.0, 2.0, 1e-6, 1.999999)
    for _ in range(500):
        assert within(mut_gaussian(edge, rng, LO, HI, sigma=2.0, prob=1.0))


def test_gaussian_mutation_changes_genes_with_probability_prob():
    rng = np.random.default_rng(7)
    assert mut_gaussian(A, rng, LO, HI, sigma=0.1, prob=0.0) == A
    assert all(x != a for x, a in zip(mut_gaussian(A, rng, LO, HI, sigma=0.1, prob=1.0), A, strict=True))
    changed = sum(x != a for _ in range(2000) for x, a in zip(mut_gaussian(A, rng, LO, HI, 0.1, 0.25), A, strict=True))
    assert changed / (2000 * 6) == pytest.approx(0.25, abs=0.02)


def test_gaussian_mutation_sigma_is_a_fraction_of_the_range():
    rng = np.random.default_rng(8)
    lo, hi = [0.0, 0.0], [2.0, 20.0]
    steps = np.array([np.subtract(mut_gaussian((1.0, 10.0), rng, lo, hi, 0.05, 1.0), (1.0, 10.0)) for _ in range(4000)])
    assert steps.std(axis=0) == pytest.approx([0.1, 1.0], rel=0.06)


def test_uniform_reset_mutation():
    rng = np.random.default_rng(9)
    assert mut_uniform_reset(A, rng, LO, HI, prob=0.0) == A
    draws = [mut_uniform_reset(A, rng, LO, HI, prob=1.0) for _ in range(1000)]
    assert all(within(d) for d in draws)
    assert np.mean(draws) == pytest.approx(1.0, abs=0.05)


# ------------------------------------------------------------------ genomes and generations


def test_round_genome_rounds_clips_and_is_idempotent():
    g = round_genome((0.12345678, -0.0000001, 2.0000004, 1.9999996), 0.0, 2.0, decimals=6)
    assert g == (0.123457, 0.0, 2.0, 2.0)
    assert str(g[1]) == "0.0"  # no -0.0
    assert round_genome(g, 0.0, 2.0, 6) == g
    assert round_genome((0.1000004,), 0.1000001, 1.0, 6) == (0.1000001,)  # a bound wins over rounding


def test_initial_population_size_bounds_rounding_and_determinism():
    config = GAConfig(population=50)
    pop = initial_population(config, PAPER_GENES, generation_rng(7, 0))
    assert len(pop) == 50 and all(len(g) == 6 and within(g) for g in pop)
    assert all(round_genome(g, LO, HI, 6) == g for g in pop)
    assert pop == initial_population(config, PAPER_GENES, generation_rng(7, 0))
    assert pop != initial_population(config, PAPER_GENES, generation_rng(8, 0))


def test_initial_population_golden():
    # Pins the stream: numpy's PCG64 default_rng([seed, generation]), uniform draws, 6 decimals.
    pop = initial_population(GAConfig(population=3), PAPER_GENES, generation_rng(0, 0))
    assert pop == [
        (1.273923, 0.539573, 0.081947, 0.033055, 1.62654, 1.825511),
        (1.213272, 1.458993, 1.08725, 1.870145, 1.631707, 0.005477),
        (1.714809, 0.067171, 1.459311, 0.351311, 1.726358, 1.082922),
    ]


def _generation(seed=0, population=12):
    config = GAConfig(population=population, elites=3, seed=seed)
    pop = initial_population(config, PAPER_GENES, generation_rng(seed, 0))
    return config, pop, sphere(pop)


def test_breed_keeps_size_puts_elites_first_unchanged_and_respects_bounds():
    config, pop, fit = _generation()
    for g in range(1, 6):
        new = breed(pop, fit, config, PAPER_GENES, generation_rng(config.seed, g))
        assert len(new) == config.population
        assert new[:3] == [pop[i] for i in ranking(fit)[:3]]
        assert all(within(x) and round_genome(x, LO, HI, 6) == x for x in new)
        assert max(sphere(new)) >= max(fit)  # elitism: the best is never lost
        pop, fit = new, sphere(new)


@pytest.mark.parametrize(
    "overrides", [{}, {"selection": "truncation", "crossover": "blend", "mutation": "uniform_reset"}]
)
def test_breed_is_deterministic_given_the_rng_state(overrides):
    config, pop, fit = _generation()
    config = dataclasses.replace(config, **overrides)
    before = (list(pop), list(fit))
    a = breed(pop, fit, config, PAPER_GENES, np.random.default_rng(11))
    assert (pop, fit) == before  # pure: the inputs are untouched
    assert a == breed(pop, fit, config, PAPER_GENES, np.random.default_rng(11))
    assert a != breed(pop, fit, config, PAPER_GENES, np.random.default_rng(12))


def test_breed_without_variation_copies_parents_exactly():
    config = GAConfig(population=10, elites=1, cx_prob=0.0, mut_prob=0.0)
    pop = initial_population(config, PAPER_GENES, generation_rng(0, 0))
    fit = sphere(pop)
    new = breed(pop, fit, config, PAPER_GENES, generation_rng(0, 1))
    known = known_fitness(new, pop, fit)
    assert None not in known and known == sphere(new)


def test_known_fitness_marks_what_changed():
    config, pop, fit = _generation()
    new = breed(pop, fit, config, PAPER_GENES, generation_rng(0, 1))
    known = known_fitness(new, pop, fit)
    assert known[:3] == sorted(fit, reverse=True)[:3]  # elites are known
    for genome, f in zip(new, known, strict=True):
        assert (f is None) == (genome not in pop)


def test_breed_rejects_mismatched_inputs():
    config, pop, fit = _generation()
    with pytest.raises(ValueError, match="fitnesses"):
        breed(pop, fit[:-1], config, PAPER_GENES, generation_rng(0, 1))
    with pytest.raises(ValueError, match="genes"):
        breed([g[:5] for g in pop], fit, config, PAPER_GENES, generation_rng(0, 1))


# ------------------------------------------------------------------ generation rng and the loop


def test_generation_rng_depends_only_on_seed_and_generation():
    first = generation_rng(3, 5).random(4)
    generation_rng(3, 4).random(1000)  # drawing elsewhere changes nothing
    assert (generation_rng(3, 5).random(4) == first).all()
    assert not (generation_rng(3, 6).random(4) == first).any()
    assert not (generation_rng(4, 5).random(4) == first).any()


def test_restart_mid_evolution_rederives_the_same_next_generation():
    config = GAConfig(population=10, generations=6, seed=42)
    history = evolve(config, PAPER_GENES, sphere)
    # A restarted coordinator holds only stored generation 3 and its fitnesses.
    stored_pop, stored_fit = history[3]
    again = breed(stored_pop, stored_fit, config, PAPER_GENES, generation_rng(42, 4))
    assert again == history[4][0]


def test_evolve_same_seed_same_generations():
    config = GAConfig(population=8, generations=5, seed=1)
    assert evolve(config, PAPER_GENES, sphere) == evolve(config, PAPER_GENES, sphere)
    assert evolve(config, PAPER_GENES, sphere) != evolve(
        GAConfig(population=8, generations=5, seed=2), PAPER_GENES, sphere
    )


def test_evolve_evaluates_only_what_changed_and_logs_each_generation():
    config = GAConfig(population=10, generations=5)
    evaluated, logged = [], []
    history = evolve(
        config, PAPER_GENES, lambda gs: evaluated.extend(gs) or sphere(gs), lambda g, p, f: logged.append(g)
    )
    assert logged == [0, 1, 2, 3, 4] and len(history) == 5
    assert len(evaluated) == len(set(evaluated))  # no genome evaluated twice
    assert len(evaluated) == len({x for pop, _ in history for x in pop})
    best = [max(f) for _, f in history]
    assert best == sorted(best)  # elitism: the best never gets worse


# ------------------------------------------------------------------ genes and config


def test_genes_from_dict_and_back():
    genes = genes_from_dict({"r1": [0, 2], "r2": [0.5, 0.5]})
    assert genes == (Gene("r1", 0.0, 2.0), Gene("r2", 0.5, 0.5))
    assert genes_to_dict(genes) == {"r1": [0.0, 2.0], "r2": [0.5, 0.5]}
    assert genome_rewards(genes, (1.5, 0.5)) == {"r1": 1.5, "r2": 0.5}
    assert genes_from_dict({f"r{i}": [0, 2] for i in range(1, 7)}) == PAPER_GENES


@pytest.mark.parametrize(
    ("data", "path", "value"),
    [
        ({"r1": [2, 0]}, "ga.genes.r1", "[2, 0]"),
        ({"r1": [0]}, "ga.genes.r1", "[0]"),
        ({"r1": [0, "x"]}, "ga.genes.r1[1]", "'x'"),
        ({}, "ga.genes", "at least one"),
    ],
)
def test_genes_from_dict_errors_name_the_field(data, path, value):
    with pytest.raises(JobError) as err:
        genes_from_dict(data)
    assert err.value.path == path and value in str(err.value)


def test_config_defaults_and_round_trip():
    config = GAConfig()
    assert (config.population, config.generations, config.elites, config.seed) == (20, 10, 2, 0)
    assert (config.selection, config.tournament_size, config.crossover, config.mutation) == (
        "tournament",
        3,
        "uniform",
        "gaussian",
    )
    assert config.genes == PAPER_GENES and config.max_evaluations == 200
    assert config.to_dict()["genes"] == {f"r{i}": [0.0, 2.0] for i in range(1, 7)}
    assert GAConfig.from_dict(config.to_dict()) == config
    custom = GAConfig.from_dict({"genes": {"r1": [0, 1], "r3": [0.5, 2]}, "population": 4})
    assert custom.genes == (Gene("r1", 0.0, 1.0), Gene("r3", 0.5, 2.0))
    pop = initial_population(custom, None, generation_rng(0, 0))  # None: the config's genes
    assert all(len(g) == 2 and 0 <= g[0] <= 1 and 0.5 <= g[1] <= 2 for g in pop)
    assert GAConfig.from_dict(None) == config
    assert GAConfig.from_dict({"cx_prob": 1}).cx_prob == 1.0 and isinstance(
        GAConfig.from_dict({"cx_prob": 1}).cx_prob, float
    )


@pytest.mark.parametrize(
    ("data", "field", "value"),
    [
        ({"popsize": 20}, "ga.popsize", "unknown key"),
        ({"population": "twenty"}, "ga.population", "'twenty'"),
        ({"population": 20.0}, "ga.population", "20.0"),
        ({"population": True}, "ga.population", "True"),
        ({"population": 1}, "ga.population", "1"),
        ({"generations": 0}, "ga.generations", "0"),
        ({"elites": 20}, "ga.elites", "20"),
        ({"elites": -1}, "ga.elites", "-1"),
        ({"cx_prob": 1.5}, "ga.cx_prob", "1.5"),
        ({"mut_prob": -0.1}, "ga.mut_prob", "-0.1"),
        ({"swap_prob": "half"}, "ga.swap_prob", "'half'"),
        ({"truncation_fraction": 0}, "ga.truncation_fraction", "0"),
        ({"selection": "roulette"}, "ga.selection", "'roulette'"),
        ({"crossover": "two_point"}, "ga.crossover", "'two_point'"),
        ({"mutation": "flip"}, "ga.mutation", "'flip'"),
        ({"tournament_size": 21}, "ga.tournament_size", "21"),
        ({"mut_sigma": float("inf")}, "ga.mut_sigma", "inf"),
        ({"blend_alpha": -0.5}, "ga.blend_alpha", "-0.5"),
        ({"decimals": 13}, "ga.decimals", "13"),
        ({"seed": -1}, "ga.seed", "-1"),
        ({"genes": {"r1": [2, 0]}}, "ga.genes.r1", "[2, 0]"),
        ({"genes": {"r1": [0, 2], "r2": [0, None]}}, "ga.genes.r2[1]", "None"),
        ({"genes": [["r1", 0, 2]]}, "ga.genes", "must be a mapping"),
    ],
)
def test_config_errors_name_the_field_and_value(data, field, value):
    with pytest.raises(JobError) as err:
        GAConfig.from_dict(data)
    assert err.value.path == field and value in str(err.value)


def test_config_errors_use_the_callers_path_and_direct_construction_validates():
    with pytest.raises(JobError) as err:
        GAConfig.from_dict({"population": 1}, path="sweep.ga")
    assert err.value.path == "sweep.ga.population"
    with pytest.raises(JobError, match=r"ga\.elites"):
        GAConfig(population=4, elites=4)
    with pytest.raises(JobError, match="must be a mapping"):
        GAConfig.from_dict([("population", 4)])
