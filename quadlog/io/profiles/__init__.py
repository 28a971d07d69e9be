"""Profiles: a container's raw topics (:class:`~quadlog.io.raw.RawLog`) into FlightLog columns.

- :mod:`.maps`: the topic map (which topic plays which role, in which frames) and the
  built-in ROS profiles detected from a log's topics;
- :mod:`.columns`: a lab's CSV or Parquet export through the ``[columns]`` of a map;
- :mod:`.ros`: ROS logs through a topic map and the aligner;
- :mod:`.thrust`: a declared thrust unit into the thrust columns (ros and columns share it);
- :mod:`.px4`: PX4 ULog;
- :mod:`.quadlog`: quadlog's own MCAP and bags (the topic table the writers share).
"""

from quadlog.io.profiles.maps import ROLES, TopicMap, detect_profile, load_map

__all__ = ["ROLES", "TopicMap", "detect_profile", "load_map"]
