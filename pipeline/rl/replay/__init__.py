"""Replay buffers of the off-policy methods: RLlib's episode buffers sampling the same
transitions faster (``episodes``) and HAC's hindsight relabelling (``hindsight``)."""
