"""Reading results: statistics over seeds, reward-curve and option plots, evaluation, rendering."""
