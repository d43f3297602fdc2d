-- decisions_base_get — the undecided topology of an epoch, if kept. Parameter: epoch.
SELECT topology FROM decision_bases WHERE epoch = ?;
