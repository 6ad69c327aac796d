"""The command-line programs: `ccrrt companion`, `ccrrt track`, `ccrrt demo`."""
