"""The VLM layer: prompt templates, keyframes, clients and the validated-reply loop.

Sits beside the pipeline: ``strep.stages.acquire`` asks for the source reply,
``strep.stages.adapt`` for the deployment and grasp replies. Replies come from a live
OpenAI-compatible server or from recorded ``vlm/<kind>.json`` files, and every reply is
validated (schema and scene/skill checks) before any stage uses it.
"""
