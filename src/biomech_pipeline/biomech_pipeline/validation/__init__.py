"""Validation of an RGBD run against a reference and a ground truth (paper §2.3, §2.6).

One job per module, ROS-free apart from reading bags:
- `agreement`: the statistics (registration, resampling, Bland-Altman, RMSE, cycles);
- `reading`: the run's and the session's bags, analyze and scale folders;
- `metrics`: every figure of the report as frozen dataclasses (`as_dict()` is
  metrics.json);
- `figures`: the PNG figures (the only module that imports matplotlib);
- `report`: the paper's figures keyed by comparison, report.md, the CSV tables and the
  console summary.
The command line is `biomech_pipeline.commands.validate`.
"""
