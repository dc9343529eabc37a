"""Lake studies: the seed paper's batch evaluation over real lake outlines, through the whole
pipeline (imagery, water, graph, PCCTP-AO* and the baselines), one task per lake."""
