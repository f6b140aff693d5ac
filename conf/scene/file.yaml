# Scenes from your own files: `orientflow scene=file scene.names=[/data/run7.h5]`
# (any path orientflow.load_scene reads; several paths make a multi-scene run).
names: ???
