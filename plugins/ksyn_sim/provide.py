"""What the sim plugin provides on request: default models and training data of a simulated cell.

The core asks through the providing hooks (`ksyn_default_model`, `ksyn_training_data`); this module
answers them. The plugin answers only for a simulated cell, one in which at least one backend
(sensor, hand or arm) is the sim plugin's, or outside a cell (a CLI command such as
`ksyn bench synergies`): a cell made wholly of real hardware never gets a model trained on
simulated data behind its back (`simulated`). Its owner trains one (`ksyn train perception`,
`ksyn train synergies`) and names it in the cell file.

- perception: the recognition SVM trained on rendered instances of the 24 training objects
  (`ksyn_sim.recognition`), cached;
- synergy: the kernelized synergy model of any published hand (`ksyn_hands`) trained on simulated
  demonstrations of the 24 training objects made for its spec (`ksyn_sim.demos`: a simulator, not human data), cached under
  `ksyn_runtime.paths.cache_dir()` and keyed by every training setting and the code that makes it,
  so `ksyn run` works on a fresh machine without a manual training step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict
from typing import Any

from ksyn_runtime.objects import TRAINING_OBJECTS
from ksyn_runtime.synergy.training import DEFAULT_SETTINGS, TrainingSettings

#: The backend kinds whose sim backend makes a cell "simulated".
SIM_KINDS = ("sensor", "hand", "arm")
#: The simulated demonstrations of the default synergy model.
DEMO_SEED = 0
DEMOS_PER_OBJECT = 5

#: The code the default synergy model depends on; its source is part of the cache key.
SYNERGY_SOURCES: tuple[str, ...] = (
    "ksyn_runtime.synergy.training", "ksyn_runtime.synergy.model", "ksyn_runtime.synergy.kmp",
    "ksyn_runtime.synergy.gmr", "ksyn_runtime.synergy.subspace", "ksyn_runtime.synergy.mapping",
    "ksyn_runtime.hands.spec", "ksyn_runtime.objects", "ksyn_sim.demos", "ksyn_sim.provide",
)

Progress = Callable[[str], None]


def simulated(cell: dict[str, Any] | None) -> bool:
    """True unless `cell` names its sensor, hand and arm backends and none of them is the sim plugin's.

    No cell (a CLI command) or a cell dict without backend sections (a test's `cell={}`) counts as
    simulated.
    """
    if cell is None:
        return True
    plugins = [cell[k].get("plugin") for k in SIM_KINDS if isinstance(cell.get(k), dict)]
    return not plugins or "sim" in plugins


def default_model(kind: str, hand: str | None, cell: dict[str, Any] | None, progress: Progress | None) -> Any:
    """The answer to `ksyn_default_model`: a model, a model path, or None."""
    if not simulated(cell):
        return None
    if kind == "perception":
        from ksyn_sim.recognition import ensure_default_model

        return ensure_default_model(progress)
    if kind == "synergy" and published(hand):
        return default_synergy_model(progress, hand=hand)
    return None


def training_data(kind: str, hand: str | None, cell: dict[str, Any] | None, options: dict[str, Any]) -> Any:
    """The answer to `ksyn_training_data`: demonstrations or a rendered recognition `Dataset`, or None."""
    if not simulated(cell):
        return None
    objects = options.get("objects")
    progress = options.get("progress")
    if kind == "synergy" and published(hand):
        return demos(objects if objects is not None else TRAINING_OBJECTS,
                     per_object=int(options.get("per_object", DEMOS_PER_OBJECT)),
                     seed=int(options.get("seed", DEMO_SEED)), progress=progress, hand=hand)
    if kind == "perception":
        from ksyn_sim.recognition import make_dataset

        return make_dataset(objects if objects is not None else TRAINING_OBJECTS,
                            int(options.get("n_orientations", 10)), int(options.get("seed", 0)), progress,
                            options.get("segmentation", "pipeline"), fallback=bool(options.get("fallback", False)),
                            viewpoints=options.get("viewpoints", "random"))
    return None


def published(hand: str | None) -> bool:
    """True when `hand` names a hand some plugin publishes (the simulated demonstrator works from its spec)."""
    from ksyn_runtime.registry import default_registry

    return isinstance(hand, str) and hand in default_registry().hands()


def demos(objects: Sequence[str] = TRAINING_OBJECTS, *, per_object: int = DEMOS_PER_OBJECT, seed: int = DEMO_SEED,
          progress: Progress | None = None, hand: str = "inspire") -> list:
    """Simulated demonstrations (`ksyn_sim.demos`) of `objects` by the published hand `hand`."""
    from ksyn_sim.demos import generate_demos

    return generate_demos(objects, per_object=per_object, seed=seed, progress=progress, spec=hand)


def default_synergy_model(progress: Progress | None = None, settings: TrainingSettings = DEFAULT_SETTINGS, *,
                          hand: str = "inspire", per_object: int = DEMOS_PER_OBJECT, seed: int = DEMO_SEED):
    """The default model of `hand`: trained on simulated demonstrations of the 24 training objects, cached.

    The file is `cache_dir()/<cache_key>.npz`; the key covers every training setting, the
    demonstrations' settings, the package version and the source of `SYNERGY_SOURCES`, so a changed
    trainer never serves a stale model. A cached file that fails to load is rebuilt. `progress`
    receives one-line messages while building.
    """
    from ksyn_runtime.errors import ModelFileError
    from ksyn_runtime.paths import cache_dir, cache_key
    from ksyn_runtime.synergy.model import SynergyModel
    from ksyn_runtime.synergy.training import train_model
    from ksyn_sim.hand import resolve_spec

    spec = resolve_spec(hand)
    key_settings = {**asdict(settings), "demo_seed": seed, "demos_per_object": per_object,
                    "hand_spec": spec.to_json()}
    path = cache_dir() / f"{cache_key(f'synergy-model-{hand}', key_settings, SYNERGY_SOURCES)}.npz"
    if path.exists():
        try:
            return SynergyModel.load(path, hand=hand, joint_names=spec.joint_names)
        except ModelFileError as exc:
            if progress is not None:
                progress(f"cached model unreadable ({exc}); rebuilding")
    if progress is not None:
        progress(f"building the default synergy model (cached at {path})")
    model = train_model(demos(TRAINING_OBJECTS, per_object=per_object, seed=seed, progress=progress, hand=hand),
                        settings, spec)
    model.save(path)
    return model
