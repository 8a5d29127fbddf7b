pytest_plugins = ["tests.fixtures_sim"]
