"""The closed loop on a rig (DESIGN §6, "Live exploration"): rank -> command -> record ->
encode -> update -> claim. :func:`tacticli.live.identify.explore_identify` is Xu 2013 online."""
