"""Test packages: tests.<area> names keep test dirs from shadowing the real packages (replay, deploy)."""
