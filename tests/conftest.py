from hypothesis import settings

pytest_plugins = ["hil.pytest_plugin"]

# The property tests draw the same examples on every run (make test, CI): a failure is then a
# change in the code, not a new draw. `pytest --hypothesis-profile=explore` draws new ones.
settings.register_profile("repeatable", derandomize=True, database=None)
settings.register_profile("explore", max_examples=500)
settings.load_profile("repeatable")
