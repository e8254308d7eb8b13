"""The only writers of what a fit hands over: calibrated.urdf, the files drivers read, report.json
and report.html."""
