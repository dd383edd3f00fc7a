"""Orchestration on top of every stage (hloc's `pipelines/`): the demo, evaluating many
submissions into a leaderboard, and the HTML report of a run. Each calls the stages' library
functions, never their command lines."""
