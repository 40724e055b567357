"""The paper's tests, automated: each plan moves the stage through the drivers only and scores what it measures."""
