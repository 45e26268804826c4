"""What a trial's env runners step: the bare task with its step counters (``task_env``), the
ReSkill hierarchy (``hierarchy``) and HAC's (``hac_env``) over it, the frozen skill model they
decode with (``skill_policy``), the residual gate (``gate``), the env runners (``runners``) and
the callbacks that count task steps and set the gate (``callbacks``)."""
