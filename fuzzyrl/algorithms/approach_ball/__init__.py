"""P0: the legged robot's approach-ball behaviour as a fuzzy controller that learns -- fuzzy
Q-learning of its rule consequents (with backup updating), then a real-valued GA on its
membership quadruples.

* :mod:`.flc` -- the AB controller (:func:`ab_controller`), its inputs, rule grid, output
  singletons and the command mapping;
* :mod:`.learner` -- eq 3 payoff, fuzzy Q over ``B`` parallel trials, start cells and the backup
  schedule, the GA's parameters and gene codings;
* :mod:`.trials` -- :class:`~.trials.Trials`, ``P`` controllers x ``B`` trials on one SoccerSim
  (fuzzy Q-learning or fixed consequents, eq 3 payoff).

The trainer ``fuzzyrl.trainers.approach_ball`` wires these to ``fuzzyrl.envs.legged.SoccerSim``.
"""

from .flc import (
    CANDIDATES,
    COMMAND_AXIS,
    DEFAULT_SETS,
    GENE_SCALE,
    INPUTS,
    MAPPINGS,
    ab_controller,
    ab_variables,
    command_from_output,
    crisp_from_firing,
    gene_scale,
    grid_infer,
    num_sets,
    quadruples_of,
    set_quadruples,
    vote_command,
)
from .gradient import GradientParams, blend_step, rollout, start_poses
from .learner import (
    PARAMETRIZATIONS,
    FuzzyQParams,
    P0GAParams,
    PayoffWeights,
    backup_stage,
    ball_goal_geometry,
    final_payoff,
    final_terms,
    fuzzy_q_batch_update,
    gene_bounds,
    genes_from_quadruples,
    normalised_firing,
    quadruples_from_genes,
    reached,
    select_rule_actions,
    start_cells,
    step_payoff,
    wrap_angle,
)

__all__ = [
    "CANDIDATES", "COMMAND_AXIS", "DEFAULT_SETS", "GENE_SCALE", "INPUTS", "MAPPINGS",
    "ab_controller", "ab_variables", "command_from_output", "crisp_from_firing", "gene_scale", "grid_infer",
    "num_sets", "quadruples_of", "set_quadruples", "vote_command",
    "PARAMETRIZATIONS", "FuzzyQParams", "P0GAParams", "PayoffWeights", "backup_stage",
    "final_payoff", "final_terms", "fuzzy_q_batch_update", "gene_bounds", "genes_from_quadruples",
    "normalised_firing", "quadruples_from_genes", "reached", "select_rule_actions", "start_cells",
    "step_payoff", "wrap_angle", "ball_goal_geometry", "GradientParams", "blend_step", "rollout", "start_poses",
]
