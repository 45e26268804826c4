"""Behaviour cloning on a collection data set (stage ``bc@<dataset>``): the start of the
``bc_finetune`` method. ``params.py`` holds its section, ``train.py`` fits and loads the policy."""
