"""The exploration stage: the paper's Table 1 and Figure 6 from the agents' own untrained
policies. ``params.py`` holds its section, ``tables.py`` runs the strategies."""
