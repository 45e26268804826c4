"""The Tune sweep of one task's methods x seeds (``run``), the layout of a trial's folder
(``trial_files``) and its MLflow run (``tracking``)."""
