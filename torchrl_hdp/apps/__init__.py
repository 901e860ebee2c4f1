"""Programs over the library: the top layer, free to import every other one.

- :mod:`~torchrl_hdp.apps.pusht_teleop`: drive the Push-T agent with the mouse and record
  demos (``python -m torchrl_hdp.apps.pusht_teleop``; needs the ``teleop`` extra).
- :mod:`~torchrl_hdp.apps.pusht_prompt_window`: a trained policy in a window, steered by
  contact prompts clicked on the block (``recipes/pusht_prompt.py``).
- :mod:`~torchrl_hdp.apps.robomimic_convert`: a robomimic HDF5 file as a native dataset,
  labelled by replaying its states (``recipes/robomimic_import.py``).

Nothing is imported here: each app pulls its optional extras (pygame, robosuite) itself.
"""
