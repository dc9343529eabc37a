"""Planning over HTTP: instances, plan and comparison jobs, policies and their branches,
lake jobs and batch studies."""
