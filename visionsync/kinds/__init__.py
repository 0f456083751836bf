"""The kinds: each ``[[sensors]]`` kind and each ``[estimator]`` kind, one registered object apiece.

Every module of this folder is a plugin that the registry (:mod:`visionsync.config.kinds`) imports
on first use; each registers the kinds it declares. A kind owns, in one place, its config
dataclass, its checks at load, what it measures or accepts, how it is described and how it is
built (:mod:`~visionsync.kinds.base`): the joint sensors (:mod:`~visionsync.kinds.joint`), the
camera (:mod:`~visionsync.kinds.camera`), motion capture (:mod:`~visionsync.kinds.mocap`), the
pass-through (:mod:`~visionsync.kinds.passthrough`), the point filters
(:mod:`~visionsync.kinds.point_filters`) and the dynamics filter (:mod:`~visionsync.kinds.dynamics`).
A new kind is a new module here. The kinds import the loop's parts; the loop
(:mod:`visionsync.experiment`) imports them, never the other way round.
"""
