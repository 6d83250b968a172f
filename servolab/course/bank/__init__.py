"""The exercise bank: the exercises of the eight notebooks, one module per notebook."""
