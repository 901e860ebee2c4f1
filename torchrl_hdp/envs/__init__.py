# Push-T needs the optional `pusht` extra (pymunk, shapely): import it lazily.
_PUSHT_EXPORTS = {"PushTEnv": "pusht", "render_pusht": "pusht", "PushTSim": "pusht_sim",
                  "BatchedPushTEnv": "pusht_batched"}
# robosuite tasks need the optional `robosuite` extra (robosuite 1.5.1, mujoco < 3.10).
_ROBOSUITE_EXPORTS = {"RobosuiteEnv": "robosuite", "make_robosuite": "robosuite_sim",
                      "MoveTEnv": "movet"}
_LAZY_EXPORTS = {**_PUSHT_EXPORTS, **_ROBOSUITE_EXPORTS}


def __getattr__(name: str):
    if name in _LAZY_EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
