"""Local structure from motion with pycolmap: the first stage of the rgb track (docs/METHOD.md §5).

`local` reconstructs one image sequence; `run` runs it over a dataset's agents into an rgb-track
submission (`coquad run sfm`); `cli` is that command.
"""
