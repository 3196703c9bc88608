"""Layer 3, the studies: the paper's offline grid and experiment
(:mod:`~tbps_teleop.studies.grid`, :mod:`~tbps_teleop.studies.experiment`,
:mod:`~tbps_teleop.studies.report`, :mod:`~tbps_teleop.studies.figures`), the live
studies through the proxy (:mod:`~tbps_teleop.studies.study`,
:mod:`~tbps_teleop.studies.study_report`, :mod:`~tbps_teleop.studies.events`,
:mod:`~tbps_teleop.studies.reliability`), the job runner both use
(:mod:`~tbps_teleop.studies.batches`) and MCAP/CSV export
(:mod:`~tbps_teleop.studies.export`).
"""
