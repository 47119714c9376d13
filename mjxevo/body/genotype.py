"""The body genotype: a CPPN on MultiNEAT (SPEC §2.1-2.5).

MultiNEAT's own RNG cannot be saved, so, like the original, every operator gets a fresh
`multineat.RNG` seeded from the caller's explicit `numpy.random.Generator`; the run's state is then just
that generator plus the serialized innovation database.
"""

from __future__ import annotations

from pathlib import Path

import multineat
import numpy as np

from mjxevo.store.files import atomic_write

NUM_INPUTS = 5  # [1.0, x, y, z, chain_length]
NUM_OUTPUTS = 5  # [empty, brick, hinge, rot0, rot90]
NUM_INITIAL_MUTATIONS = 10
MULTINEAT_SEED_BOUND = 2**31  # the original seeds each multineat RNG with randint(0, 2**31)


def multineat_params() -> multineat.Parameters:
    """The original's `_make_multineat_params` (SPEC §2.2); unlisted fields keep MultiNEAT defaults."""
    p = multineat.Parameters()
    p.OverallMutationRate = 0.15
    p.MutateAddNeuronProb = 0.01
    p.MutateAddLinkProb = 0.08
    p.MutateRemLinkProb = 0.02
    p.MutateWeightsProb = 0.90
    p.MutateNeuronActivationTypeProb = 0.03
    p.MutateActivationAProb = 0.0
    p.ActivationAMutationMaxPower = 0.5
    p.MinActivationA = 0.05
    p.MaxActivationA = 6.0
    p.RecurrentProb = 0.0
    p.AllowLoops = False
    p.MaxWeight = 8.0
    p.WeightMutationMaxPower = 0.2
    p.WeightReplacementMaxPower = 1.0
    p.MutateOutputActivationFunction = False
    p.MutateNeuronTraitsProb = 0.0
    p.MutateLinkTraitsProb = 0.0
    p.ActivationFunction_Tanh_Prob = 1.0
    p.ActivationFunction_SignedStep_Prob = 1.0
    p.ActivationFunction_SignedGauss_Prob = 1.0
    p.ActivationFunction_SignedSine_Prob = 1.0
    p.ActivationFunction_Linear_Prob = 1.0
    p.ActivationFunction_UnsignedSigmoid_Prob = 0.0
    p.ActivationFunction_SignedSigmoid_Prob = 0.0
    p.ActivationFunction_UnsignedStep_Prob = 0.0
    p.ActivationFunction_UnsignedGauss_Prob = 0.0
    p.ActivationFunction_Abs_Prob = 0.0
    p.ActivationFunction_UnsignedSine_Prob = 0.0
    p.ActivationFunction_TanhCubic_Prob = 0.0
    # The values the original ran with: its `multineat.Parameters()` (multineat 0.12's constructor, which
    # does not call Reset()) and it never sets them. SPEC §2.2 lists Reset()'s 64 and false, not the
    # constructor's. Pinned, so another multineat build cannot change them. LinkTries is how often
    # add-link draws a candidate link, so it changes a mutation's RNG stream; NeuronTries is not exposed.
    p.LinkTries = 32
    p.SplitRecurrent = True
    return p


PARAMS = multineat_params()


def innovation_database() -> multineat.InnovationDatabase:
    """One body innovation database per run (SPEC §2.2)."""
    return multineat.InnovationDatabase()


def multineat_rng(seed: int) -> multineat.RNG:
    rng = multineat.RNG()
    rng.Seed(int(seed))
    return rng


def draw_multineat_seed(rng: np.random.Generator) -> int:
    return int(rng.integers(0, MULTINEAT_SEED_BOUND))


def _mutate(genome: multineat.Genome, innov_db: multineat.InnovationDatabase, seed: int) -> multineat.Genome:
    return genome.MutateWithConstraints(False, multineat.SearchMode.BLENDED, innov_db, PARAMS, multineat_rng(seed))


def initial_genome(innov_db: multineat.InnovationDatabase, seed: int, genome_id: int = 0) -> multineat.Genome:
    """Perceptron 5 -> 5 with zero weights, then 10 constrained mutations (SPEC §2.3).

    `seed` seeds the one multineat RNG used for all 10 mutations, as `random_v1` does.
    """
    genome = multineat.Genome(
        genome_id,
        NUM_INPUTS,
        0,  # hidden
        NUM_OUTPUTS,
        False,  # FS-NEAT
        multineat.ActivationFunction.TANH,  # outputs
        multineat.ActivationFunction.TANH,  # hidden
        0,  # seed type
        PARAMS,
        0,  # hidden layers
    )
    rng = multineat_rng(seed)
    for _ in range(NUM_INITIAL_MUTATIONS):
        genome = genome.MutateWithConstraints(False, multineat.SearchMode.BLENDED, innov_db, PARAMS, rng)
    return genome


def mutate(genome: multineat.Genome, innov_db: multineat.InnovationDatabase, seed: int) -> multineat.Genome:
    """Exactly one constrained mutation (SPEC §2.4); the parent is not modified."""
    return _mutate(genome, innov_db, seed)


def crossover(
    parent1: multineat.Genome,
    parent2: multineat.Genome,
    seed: int,
    fitness1: float = 0.0,
    fitness2: float = 0.0,
) -> multineat.Genome:
    """`MateWithConstraints(parent2, mate_average=False, interspecies=False)` (SPEC §2.5).

    MultiNEAT returns an unchanged copy of the mother when both genomes have the same ID: the
    `reference` profile keeps every ID at 0 (so this is a copy of parent 1); `clean` gives genomes
    distinct IDs (`with_id`) so that a real NEAT crossover happens. There the fitter parent (MultiNEAT
    compares the genomes' `GetFitness`) gives the disjoint and excess genes, so the parents' fitness
    is set on copies first; at equal fitness MultiNEAT prefers the genome with fewer links.
    """
    mother, father = multineat.Genome(parent1), multineat.Genome(parent2)
    mother.SetFitness(float(fitness1))
    father.SetFitness(float(fitness2))
    return mother.MateWithConstraints(father, False, False, multineat_rng(seed), PARAMS)


def with_id(genome: multineat.Genome, genome_id: int) -> multineat.Genome:
    copy = multineat.Genome(genome)
    copy.SetID(int(genome_id))
    return copy


def serialize(genome: multineat.Genome) -> str:
    return genome.Serialize()


class GenomeFormatError(ValueError):
    """A body genome file or text is malformed."""


def deserialize(text: str, source: str = "<genome text>") -> multineat.Genome:
    """Parse a genome written by `serialize`, naming `source` in errors."""
    if not text.strip().startswith("{"):
        raise GenomeFormatError(f"{source}: not a serialized MultiNEAT genome (expected JSON text)")
    genome = multineat.Genome()
    try:
        genome.Deserialize(text)
    except Exception as e:  # cereal raises RuntimeError subclasses with terse messages
        raise GenomeFormatError(f"{source}: malformed MultiNEAT genome: {e}") from None
    if genome.NumInputs() != NUM_INPUTS or genome.NumOutputs() != NUM_OUTPUTS:
        raise GenomeFormatError(
            f"{source}: expected a CPPN with {NUM_INPUTS} inputs and {NUM_OUTPUTS} outputs, "
            f"got {genome.NumInputs()} and {genome.NumOutputs()}"
        )
    return genome


def read_genome(path: str | Path) -> multineat.Genome:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise GenomeFormatError(f"{path}: cannot read genome file: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise GenomeFormatError(f"{path}: not a serialized MultiNEAT genome (not UTF-8 text: byte {e.start}, {e.reason})") from None
    return deserialize(text, str(path))


def write_genome(genome: multineat.Genome, path: str | Path) -> None:
    """Write atomically (`store.files.atomic_write`), so a crash never leaves half a genome."""
    atomic_write(path, serialize(genome))


def random_initial_genome(rng: np.random.Generator, innov_db: multineat.InnovationDatabase | None = None) -> multineat.Genome:
    """An initial genome (SPEC §2.3) whose multineat seed is drawn from `rng`."""
    return initial_genome(innov_db if innov_db is not None else innovation_database(), draw_multineat_seed(rng))


def random_drifted_genome(rng: np.random.Generator, innov_db: multineat.InnovationDatabase, max_mutations: int) -> multineat.Genome:
    """An initial genome plus 0..max_mutations further mutations (uniform): bodies as a drifting
    population holds them; used for test and benchmark samples."""
    genome = random_initial_genome(rng, innov_db)
    for _ in range(int(rng.integers(0, max_mutations + 1))):
        genome = mutate(genome, innov_db, draw_multineat_seed(rng))
    return genome
