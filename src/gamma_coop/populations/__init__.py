"""Simulated partner populations: self-play / FCP, MEP (`selfplay`), CoMeDi (`comedi`) and their datasets
(`dataset`). Their artifact, a directory of members, is `gamma_coop.partners.population`."""
