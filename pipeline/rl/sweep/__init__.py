"""The Tune sweep of one task's methods x seeds (``run``), the layout of a trial's folder
(``trial_files``), where the folders are kept (``storage``), its MLflow run (``tracking``) and
the cost of a sweep (``plan``)."""
