# Smoke scale: the whole pipeline end to end in minutes; used by the tests and CI.
# Overlay over params.yaml: only keys that params.yaml has.
run:
  seed: 0
collect:
  datasets:
    block:
      episodes: 200
    hook:
      episodes: 100
  episodes_per_shard: 50
