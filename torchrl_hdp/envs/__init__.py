# Push-T needs the optional `pusht` extra (pymunk, shapely): import it lazily.
_PUSHT_EXPORTS = {"PushTEnv": "pusht", "render_pusht": "pusht", "PushTSim": "pusht_sim"}


def __getattr__(name: str):
    if name in _PUSHT_EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_PUSHT_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
