"""The mission-planning service: imagery, water probability, lake graphs, jobs and the API.

See `ARCHITECTURE.md` in the shared folder for the parts planned here; the planner it calls
lives in `shared.planning` so that the boat can replan with the same code.
"""
