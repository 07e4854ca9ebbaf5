"""The operator's live view: a web page (plain HTML, JS and SVG shipped in this package,
no CDN) with each unit's CV and MV tables, trends, controller and RTO status, and the
operator's changes; no ROS here (:mod:`chem_apc.ros.apc_view_node` bridges it to the nodes).
"""
