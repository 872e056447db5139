"""The grasp service: one RGB-D frame over HTTP in, UG-Net V2 grasps in pixel, camera and robot frames out.

`python -m service` serves it; `service.app.create_app` builds the FastAPI app. `manifest`, `preprocess` and
`postprocess` are the seam shared with training and evaluation and import neither FastAPI nor onnxruntime.
"""
