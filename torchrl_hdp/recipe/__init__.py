"""The builder every recipe runs on: a config in, the run's parts (and the run) out.

``compose(task, method, preset, overrides)`` builds the config from ``configs/`` (by task:
pusht | lift | can | square | tilt | movet, method: hdp | dp, preset: smoke | cpu | cpu_long |
paper);
``make_data``, ``make_loss``, ``make_eval``, ``make_trainer`` and ``visualise`` turn it into the
run's parts, and ``run`` chains them (``main`` adds the command line and the folder's lock).
``load_policy`` reads a trained planner back from a run folder.

>>> from torchrl_hdp.recipe import compose
>>> cfg = compose("can", "dp", "smoke")
>>> cfg.task.name, cfg.model.use_guider, cfg.data.root
('can', False, 'outputs/data/smoke_can_ph')
"""

from torchrl_hdp.recipe.checkpoint import (
    INFERENCE_KEYS,
    load_policy,
    make_trainer,
    signature_of,
    start_run,
)
from torchrl_hdp.recipe.config import (
    CONFIG_DIR,
    METHODS,
    PRESETS,
    TASKS,
    compose,
    parse_cli,
    point_encoder,
    validate_config,
)
from torchrl_hdp.recipe.parts import (
    Data,
    Evaluation,
    make_data,
    make_eval,
    make_loss,
    make_modules,
    make_planner,
    sense_contacts,
    visualise,
)
from torchrl_hdp.recipe.pipeline import main, run, table

__all__ = ["CONFIG_DIR", "Data", "Evaluation", "INFERENCE_KEYS", "METHODS", "PRESETS", "TASKS",
           "compose", "load_policy", "main", "make_data", "make_eval", "make_loss",
           "make_modules", "make_planner", "make_trainer", "parse_cli", "point_encoder", "run",
           "sense_contacts", "signature_of", "start_run", "table", "validate_config", "visualise"]
