"""The bottom layer of the loop: the types plants and controllers share (the platoon's state,
the plant interface, the vehicle model). It imports nothing of ``sim``, ``control`` or above."""
