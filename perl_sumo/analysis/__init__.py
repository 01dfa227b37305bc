"""Reading results: metrics as pure functions of step logs, tables, reports and figures."""
