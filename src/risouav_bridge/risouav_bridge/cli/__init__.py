"""
The `risouav` command line, one module per verb (as ros2bag's verb/ modules).

Each verb module has `add_arguments(parser)` and `main(args)` (args: the parsed namespace;
returns the exit code); `cli.main` registers them explicitly and dispatches. Verbs: plan,
mission, demo, launch, replay, log (info, export, plot, recover and `reproduce`, whose verb
module is cli.reproduce).
"""
