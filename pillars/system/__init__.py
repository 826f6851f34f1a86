"""Deployments: the process table, the launcher, the router, health checks, compose files, runs and recording."""
