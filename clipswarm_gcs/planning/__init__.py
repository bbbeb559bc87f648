"""Stage 2, Formation -> Plan: place the shape, assign vehicles, time every move, check it, export it."""
