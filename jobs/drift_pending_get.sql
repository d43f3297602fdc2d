-- Pending differences from the baseline, in their stored order.
SELECT event, first_epoch, count, alerted FROM drift_pending ORDER BY ord;
