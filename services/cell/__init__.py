"""The cell as a service: the headless cell (links, capture, vision, the pick sequence),
its command surface for a line controller (:mod:`services.cell.control`) and the OPC UA
server that presents it (:mod:`services.cell.opcua_server`).

``app`` constructs the links, workers and the server and hands them in; nothing here
constructs a device.
"""
