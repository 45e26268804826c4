stages:
  # collect@<dataset>: scripted controllers + Perlin noise on Ray actors -> Parquet shards.
  # The output is persisted: an interrupted run resumes (the stage itself clears shards that
  # new parameters invalidate, see pipeline/collect.py).
  collect:
    foreach: ${collect.datasets}
    do:
      cmd: python -m stages.collect --dataset ${key}
      deps:
        - stages/collect.py
        - pipeline/config.py
        - pipeline/paths.py
        - pipeline/sections.py
        - pipeline/runtime.py
        - pipeline/collect.py
        - pipeline/collect_params.py
        - pipeline/noise.py
        - pipeline/data
        - pipeline/envs
        - pipeline/controllers
      params:
        - scale
        - run.seed
        - noise
        - collect.datasets.${key}
        - collect.horizon
        - collect.keep_failed
        - collect.steps_after_success
        - collect.episodes_per_shard
        - envs
        - params/${scale}.yaml:
      outs:
        - data/trajectories/${key}:
            persist: true
      metrics:
        - metrics/collect-${key}.json

  # skills@<dataset>: VAE skill embedding + conditional real NVP skill prior, trained jointly on
  # H-step windows of the data set; one MLflow run per execution (experiment skills-<dataset>).
  # envs is a dependency because the exploration metrics run the downstream envs.
  skills:
    foreach: ${collect.datasets}
    do:
      cmd: python -m stages.skills --dataset ${key}
      deps:
        - stages/skills.py
        - pipeline/config.py
        - pipeline/paths.py
        - pipeline/sections.py
        - pipeline/runtime.py
        - pipeline/skills
        - pipeline/data
        - pipeline/envs
        - data/trajectories/${key}
      params:
        - scale
        - run.seed
        - skills
        - envs
        - params/${scale}.yaml:
      outs:
        - models/skills/${key}/skill_model.pt
        - models/skills/${key}/skill_space.png
      metrics:
        - models/skills/${key}/metrics.json
      plots:
        - models/skills/${key}/history.csv:
            x: epoch
            y: val_recon_mse

  # bc@<dataset>: behaviour cloning on the data set (the bc_finetune baseline's start), on the
  # inputs the flat methods see: normalised with the data set's skill model statistics.
  bc:
    foreach: ${collect.datasets}
    do:
      cmd: python -m stages.bc --dataset ${key} --no-progress
      deps:
        - stages/bc.py
        - pipeline/config.py
        - pipeline/paths.py
        - pipeline/sections.py
        - pipeline/bc
        - pipeline/rl/modules/ppo.py
        - pipeline/skills
        - pipeline/data
        - data/trajectories/${key}
        - models/skills/${key}/skill_model.pt
      params:
        - scale
        - run.seed
        - bc
        - params/${scale}.yaml:
      outs:
        - models/bc/${key}/policy.pt
        - models/bc/${key}/history.json
      metrics:
        - models/bc/${key}/metrics.json

  # rl@<task>: Tune sweep of rl.methods x rl.seeds, one RLlib run per trial (the hierarchy with the
  # frozen skill model, or a flat baseline); one MLflow run per trial (experiment rl-<task>). The
  # sweep folder is persisted: an interrupted sweep resumes from its checkpoints, and a rerun
  # trains only the trials whose own fingerprint changed (pipeline/rl/sweep/run.py). Every output
  # of every stage is cached, so `dvc push` / `dvc pull` carry a whole run (docs/sharing.md).
  rl:
    foreach: ${rl.tasks}
    do:
      cmd: python -m stages.rl --task ${key}
      deps:
        - stages/rl.py
        - pipeline/config.py
        - pipeline/paths.py
        - pipeline/sections.py
        - pipeline/runtime.py
        - pipeline/rl
        - pipeline/bc
        - pipeline/skills
        - pipeline/data/shards.py
        - pipeline/envs
        - models/skills/${item.skills}/skill_model.pt
        - models/bc/${item.skills}/policy.pt
      params:
        - scale
        - run.seed
        - rl
        - envs
        - params/${scale}.yaml:
      outs:
        - runs/rl/${key}:
            persist: true
        - results/${key}.json
        - results/videos/${key}
        - models/rl/${key}   # exported policies (weights only), replayed by stages.rollout
      metrics:
        - metrics/rl-${key}.json

  # exploration: the paper's Table 1 and Figure 6 from the methods' own untrained policies
  # (exploration.strategies) on exploration.tasks; the report draws them (pipeline/exploration/tables.py).
  exploration:
    cmd: python -m stages.exploration
    deps:
      - stages/exploration.py
      - pipeline/config.py
      - pipeline/paths.py
      - pipeline/sections.py
      - pipeline/runtime.py
      - pipeline/exploration
      - pipeline/rl
      - pipeline/skills
      - pipeline/data/shards.py
      - pipeline/envs
      - models/skills
    params:
      - scale
      - exploration
      - skills.exploration
      - rl
      - envs
      - params/${scale}.yaml:
    outs:
      - results/exploration.json
    metrics:
      - metrics/exploration.json

  # report: success-rate curves per task (mean and spread over seeds, one line per method, the
  # scripted controller dashed), the exploration table, reports/summary.md. The scripted baseline
  # runs the controllers in the task envs, hence their code and params.
  report:
    cmd: python -m stages.report
    deps:
      - stages/report.py
      - pipeline/config.py
      - pipeline/paths.py
      - pipeline/sections.py
      - pipeline/runtime.py
      - pipeline/data/shards.py
      - pipeline/report
      - pipeline/rl/stage.py
      - pipeline/rl/evaluation/results.py
      - pipeline/controllers
      - pipeline/envs
      - results
      - models/skills
    params:
      - scale
      - report
      - exploration
      - rl.methods
      - rl.tasks
      - envs
      - params/${scale}.yaml:
    outs:
      - reports
    metrics:
      - metrics/report.json

# `dvc plots show` / `dvc plots diff`: the RL success curves, a panel per task and a line per
# method (mean over seeds; template .dvc/plots/methods.json), and the skill-model loss above.
plots:
  - rl_success_deterministic:
      template: methods
      x: env_steps
      y:
        reports/curves.csv: success_rate
      title: deterministic success rate (mean over seeds) against task env steps
  - rl_success_stochastic:
      template: methods
      x: env_steps
      y:
        reports/curves.csv: stochastic_success_rate
      title: stochastic success rate (mean over seeds) against task env steps
