"""slipstudy: from test-drive videos and wheel logs to a validated dynamics model with wheel slip."""
