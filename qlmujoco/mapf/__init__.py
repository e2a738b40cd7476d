"""Multi-agent path finding (MAPF): one algorithm a module, each readable alone with its reference."""
